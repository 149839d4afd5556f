"""The CPU qnav runs on, without importing torch: its feature flags, small C libraries built for it, and MKL's fast
kernels on AMD processors.

torch's CPU wheels link Intel's MKL for float32 matrix products, and MKL runs its AVX-512 kernels only where the
processor says it is Intel's: on an AMD processor with AVX-512 (Zen 4 and later) it runs its AVX2 ones. On this
project's EPYC, one thread, the products of the default network's layers (512 x 152 x 256, 512 x 256 x 256) run at
77 GFLOP/s with MKL's choice and at 185 with the AVX-512 kernels; an update is mostly such products, so training
runs 1.6-2.2x as fast (`qnav bench-train` in turns, BENCHMARKS.md). MKL asks one function,
`mkl_serv_intel_cpu_true`, and a library that defines it as 1, loaded into the process's global scope before torch
loads MKL, answers first; MKL then picks its kernels by the CPU's feature flags, as on an Intel processor with the
same ones.

`import qnav` loads that library (`load_mkl_shim`) when all of these hold: Linux on x86-64, an AMD CPU with
AVX-512F, torch not yet imported (MKL's symbol is bound when torch loads: `import qnav` before `import torch`), a C
compiler for the one-line library (built once into inductor's cache directory, like the simulator's kernels), and
`QNAV_MKL_SHIM` not set to 0. Worker processes start with the `qnav` command or import qnav first, so they have it
too. Numerics: the AVX-512 kernels sum in another order, so products differ from the AVX2 path's in the last bits
(as an Intel host's do from an AMD host's), and a brain trained with one path is not bit for bit the brain the
other would train. A brain records which path trained it (`provenance.mkl_shim`).
"""

from __future__ import annotations

import ctypes
import getpass
import hashlib
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

MKL_SHIM_SOURCE = "int mkl_serv_intel_cpu_true(void) { return 1; }\n"
_shim: ctypes.CDLL | None = None  # the loaded library, kept so that it stays loaded


def cache_dir() -> Path:
    """Inductor's cache directory, found by inductor's rule (`TORCHINDUCTOR_CACHE_DIR`, else `torchinductor_<user>`
    in the temporary directory) without importing inductor, which takes seconds: looking for a package or the C
    kernel costs an uncompiled world's start nothing."""
    root = os.environ.get("TORCHINDUCTOR_CACHE_DIR")
    if root is None:
        try:
            user = getpass.getuser()
        except (KeyError, ModuleNotFoundError, OSError):
            user = f"uid_{os.getuid()}" if hasattr(os, "getuid") else "unknown_user"
        root = os.path.join(tempfile.gettempdir(), "torchinductor_" + re.sub(r'[\\/:*?"<>|]', "_", user))
    return Path(root).absolute()


def _cpuinfo() -> str:
    try:
        return Path("/proc/cpuinfo").read_text()
    except OSError:
        return ""


def cpu_flags() -> str:
    """The CPU's feature flags (its instruction sets: what inductor's kernels are built for), as the OS lists them."""
    line = next((line for line in _cpuinfo().splitlines() if line.startswith(("flags", "Features"))), None)
    return platform.processor() if line is None else line


def c_compiler() -> str | None:
    """The system's C compiler (`CC`, else `cc` or `gcc` on the path), or None."""
    return os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")


def library_path(compiler: str, source: str, name: str, flags: list[str]) -> Path:
    """Where a library built from `source` lives: inductor's cache directory, named by its source, compiler, flags
    and machine."""
    key = "\n".join((source, compiler, *flags, platform.machine(), platform.system()))
    return cache_dir() / "qnav_native" / f"{name}_{hashlib.sha256(key.encode()).hexdigest()[:32]}.so"


def build_library(source: str, name: str, flags: list[str]) -> Path | None:
    """The C `source` built as a shared library with `flags` on first use and kept at `library_path`; None where no
    C compiler is found or the build fails or cannot be written."""
    compiler = c_compiler()
    if compiler is None:
        return None
    path = library_path(compiler, source, name, flags)
    try:
        if not path.exists():
            path.parent.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=path.parent) as work:
                code, built = Path(work) / f"{name}.c", Path(work) / f"{name}.so"
                code.write_text(source)
                command = [compiler, *flags, str(code), "-o", str(built), "-lm"]
                if subprocess.run(command, capture_output=True).returncode != 0:
                    return None
                os.replace(built, path)  # whole or not at all: another process may be loading it
    except (OSError, subprocess.SubprocessError):
        return None
    return path


def wants_mkl_shim(cpuinfo: str, system: str, machine: str, environ: dict) -> bool:
    """Whether MKL would run slower kernels than the CPU allows (an AMD x86-64 CPU with AVX-512F, on Linux) and the
    user has not turned the shim off (`QNAV_MKL_SHIM=0`)."""
    if environ.get("QNAV_MKL_SHIM", "1") == "0" or system != "Linux" or machine not in ("x86_64", "AMD64"):
        return False
    vendor = next((line for line in cpuinfo.splitlines() if line.startswith("vendor_id")), "")
    flags = next((line for line in cpuinfo.splitlines() if line.startswith("flags")), "")
    return "AuthenticAMD" in vendor and " avx512f" in flags


def load_mkl_shim() -> bool:
    """Load the library that lets MKL choose its kernels by the CPU's flags, where `wants_mkl_shim` and torch is not
    imported yet; whether it is loaded (now or before)."""
    global _shim
    if _shim is not None:
        return True
    if "torch" in sys.modules or not wants_mkl_shim(_cpuinfo(), platform.system(), platform.machine(), os.environ):
        return False
    path = build_library(MKL_SHIM_SOURCE, "mkl_shim", ["-O2", "-shared", "-fPIC"])
    if path is None:
        return False
    try:
        _shim = ctypes.CDLL(str(path), mode=os.RTLD_GLOBAL)  # global: torch's MKL, loaded after, finds it first
    except OSError:
        return False
    return True


def mkl_shim_loaded() -> bool:
    """Whether this process runs MKL with the shim (`load_mkl_shim`)."""
    return _shim is not None
