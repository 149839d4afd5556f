"""qnav.cpu: MKL's AVX-512 kernels on AMD processors (the shim loaded on `import qnav`), and when it stays off."""

import json
import os
import platform
import subprocess
import sys

import pytest

from qnav import cpu

AMD = "vendor_id\t: AuthenticAMD\nflags\t\t: fpu sse avx2 avx512f avx512bw\n"
INTEL = "vendor_id\t: GenuineIntel\nflags\t\t: fpu sse avx2 avx512f avx512bw\n"
OLD_AMD = "vendor_id\t: AuthenticAMD\nflags\t\t: fpu sse avx2\n"
HERE = cpu.wants_mkl_shim(cpu._cpuinfo(), platform.system(), platform.machine(), os.environ)

# a float32 product of the default network's second layer's size, in a process of its own: whether the shim is
# loaded, the product's bytes (hashed) and its largest error against float64
PRODUCT = """
import hashlib, json
{first}
import torch
from qnav import cpu
torch.set_num_threads(1)
g = torch.Generator().manual_seed(0)
a, b = torch.randn(512, 256, generator=g), torch.randn(256, 256, generator=g)
product = a @ b
error = ((product.double() - a.double() @ b.double()).abs().max() / (a.double().abs() @ b.double().abs()).max())
print(json.dumps([cpu.mkl_shim_loaded(), hashlib.sha256(product.numpy().tobytes()).hexdigest(), error.item()]))
"""


def product(first: str, **env: str) -> tuple[bool, str, float]:
    code = PRODUCT.format(first=first)
    done = subprocess.run(
        [sys.executable, "-c", code], env={**os.environ, **env}, capture_output=True, text=True, check=True
    )
    return tuple(json.loads(done.stdout))


@pytest.mark.parametrize(
    ("cpuinfo", "system", "machine", "environ", "wanted"),
    [
        (AMD, "Linux", "x86_64", {}, True),
        (AMD, "Linux", "x86_64", {"QNAV_MKL_SHIM": "0"}, False),  # turned off
        (AMD, "Linux", "x86_64", {"QNAV_MKL_SHIM": "1"}, True),
        (INTEL, "Linux", "x86_64", {}, False),  # MKL picks its AVX-512 kernels itself
        (OLD_AMD, "Linux", "x86_64", {}, False),  # no AVX-512 to pick
        (AMD, "Darwin", "x86_64", {}, False),
        (AMD, "Linux", "aarch64", {}, False),
    ],
)
def test_the_shim_is_wanted_on_amd_processors_with_avx512_only(cpuinfo, system, machine, environ, wanted):
    assert cpu.wants_mkl_shim(cpuinfo, system, machine, environ) is wanted


def test_the_test_process_runs_with_the_kernels_the_qnav_command_has():
    """conftest imports qnav before torch, as the command does: where the shim is wanted (and a C compiler builds
    it), the tests run with it."""
    assert cpu.mkl_shim_loaded() is (HERE and cpu.c_compiler() is not None)


@pytest.mark.skipif(not HERE or cpu.c_compiler() is None, reason="MKL picks its own kernels on this CPU")
def test_with_the_shim_mkl_runs_other_kernels_as_exact_as_its_own():
    """`import qnav` before torch loads the shim, and MKL's products then come from other kernels (their sums in
    another order: other last bits), as close to float64's as its own; off by QNAV_MKL_SHIM=0, and off when torch
    came first (MKL's choice is bound when torch loads)."""
    shim, with_shim, shim_error = product("import qnav")
    off, without, own_error = product("import qnav", QNAV_MKL_SHIM="0")
    late, late_bytes, _ = product("import torch, qnav")
    assert (shim, off, late) == (True, False, False)
    assert with_shim != without and late_bytes == without
    assert shim_error < 1e-6 and own_error < 1e-6
