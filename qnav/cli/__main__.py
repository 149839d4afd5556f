from qnav.cli import main

main()
