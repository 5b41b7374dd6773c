"""What a job's numbers were computed with: the kernel set, the math libraries, the threads
and the determinism switches of the process that ran it.

The same seeds and the same code give other floats on another kernel set: ATen picks its
vectorised kernels by the CPU's width (a normal draw under AVX2 differs from one under the
default kernels), MKL and oneDNN pick their own code paths from the CPU unless pinned, and a
GPU has its own kernels again. A record or a checkpoint therefore says which class of
numerics produced it (`Numerics.numerics_class`): two results of one job id can only agree
byte for byte within one class.

The class names what decides the bytes and nothing else: the kernel set each library ran
(a pin from the environment where one is set, else what the hardware offers), or the GPU
model with its CUDA and cuDNN. Versions, threads and switches go in the details
(`Numerics.to_dict`) beside it. The CPU's model name is left out of both: two machines of
one kernel set compute the same bytes, and a record must not differ between them.
"""

from __future__ import annotations

import functools
import json
import os
import platform
import re
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

# The environment variables that pin a library's kernel set (read by the libraries when they
# load, so they must be set before torch is imported).
PIN_VARIABLES: tuple[str, ...] = ("ATEN_CPU_CAPABILITY", "MKL_CBWR", "DNNL_MAX_CPU_ISA")
# The portable mode: every library on its AVX2 kernels, which every x86 CPU of the last
# decade runs (AVX-512 machines included), so a CPU job computes the same bytes on any of
# them (MKL's conditional numerical reproducibility). ATen and oneDNN pick these kernels on
# an AVX2 machine anyway; unpinned MKL may not (on the AMD EPYC here training bytes differ).
PORTABLE_PINS: dict[str, str] = {
    "ATEN_CPU_CAPABILITY": "avx2",
    "MKL_CBWR": "AVX2",
    "DNNL_MAX_CPU_ISA": "AVX2",
}
PORTABLE_CLASS = "cpu/avx2"
# `INTACT_NUMERICS=native` leaves the kernels to the hardware: jobs then carry the driver's
# class in their ids, and run only where a process computes with that class.
MODE_VARIABLE = "INTACT_NUMERICS"
MODES: tuple[str, ...] = ("portable", "native")
_CPUINFO = Path("/proc/cpuinfo")


class NumericsMismatch(RuntimeError):
    """A job asked for one numerics class and this process computes with another."""


@dataclass(frozen=True)
class Numerics:
    device: str  # "cpu", "cuda", "mps"
    cpu_capability: str  # the kernel set ATen dispatches to (torch.backends.cpu)
    hardware_isa: str  # the widest vector set the CPU offers: avx512, avx2, default, or the arch
    pins: dict[str, str] = field(default_factory=dict)  # PIN_VARIABLES set in the process
    torch: str = ""
    blas: str = ""
    onednn: str = ""
    threads: int = 1
    deterministic: bool = False
    gpu: str | None = None
    cuda: str | None = None
    cudnn: str | None = None
    cudnn_deterministic: bool | None = None
    cudnn_benchmark: bool | None = None
    tf32_matmul: bool | None = None
    cpu_vendor: str = ""  # amd, intel, ...: unpinned MKL picks its code path by vendor too

    @property
    def numerics_class(self) -> str:
        """The class whose members compute the same bytes: `cpu/avx2` where ATen, MKL and
        oneDNN are all pinned to AVX2 (the portable mode), else each library's set, as
        `cpu/aten-avx2+mkl-auto-amd-avx2+dnnl-avx2` for an unpinned AMD EPYC, and
        `cuda/<GPU>/cuda-<v>/cudnn-<v>[/tf32]` on a GPU."""
        if self.device.startswith("cuda"):
            parts = ["cuda", self.gpu or "unknown", f"cuda-{self.cuda}", f"cudnn-{self.cudnn}"]
            if self.tf32_matmul:
                parts.append("tf32")
            return "/".join(parts)
        aten = self.cpu_capability.lower().replace(" ", "-")
        # unpinned, MKL chooses by vendor as well as width (its AVX2 path on an AMD EPYC is
        # not the one MKL_CBWR=AVX2 pins: other training bytes, measured)
        auto = "-".join(x for x in ("auto", self.cpu_vendor, self.hardware_isa) if x)
        mkl = self.pins.get("MKL_CBWR", auto).lower()
        dnnl = self.pins.get("DNNL_MAX_CPU_ISA", self.hardware_isa).lower()
        head = "cpu" if self.device == "cpu" else self.device
        if aten == mkl == dnnl:
            return f"{head}/{aten}"
        return f"{head}/aten-{aten}+mkl-{mkl}+dnnl-{dnnl}"

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)


@functools.cache
def _cpuinfo() -> str:
    """This machine's /proc/cpuinfo (empty where there is none), read once."""
    try:
        return _CPUINFO.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return ""


def hardware_isa(cpuinfo: str | None = None) -> str:
    """The widest x86 vector set ATen could use here (its own AVX512 level asks for
    avx512f, bw, vl and dq; AVX2 for avx2 and fma); elsewhere the machine's architecture."""
    cpuinfo = _cpuinfo() if cpuinfo is None else cpuinfo
    flags: set[str] = set()
    for line in cpuinfo.splitlines():
        if line.startswith("flags"):
            flags = set(line.partition(":")[2].split())
            break
    if not flags:
        return platform.machine().lower() or "unknown"
    if {"avx512f", "avx512bw", "avx512vl", "avx512dq"} <= flags:
        return "avx512"
    if {"avx2", "fma"} <= flags:
        return "avx2"
    return "default"


def cpu_vendor(cpuinfo: str | None = None) -> str:
    """amd, intel, or the raw vendor id (empty where the system does not say)."""
    cpuinfo = _cpuinfo() if cpuinfo is None else cpuinfo
    for line in cpuinfo.splitlines():
        if line.startswith("vendor_id"):
            raw = line.partition(":")[2].strip()
            return {"AuthenticAMD": "amd", "GenuineIntel": "intel"}.get(raw, raw.lower())
    return ""


def library_versions(config: str) -> tuple[str, str]:
    """The BLAS and oneDNN builds as torch's build configuration names them."""
    blas = ""
    mkl = re.search(r"Math Kernel Library Version ([^\n]+?)(?: for |\n|$)", config)
    if mkl:
        blas = f"mkl {mkl[1].strip()}"
    else:
        info = re.search(r"BLAS_INFO=([^,\s]+)", config)
        blas = info[1] if info else ""
    dnn = re.search(r"MKL-DNN (v[\w.]+)", config) or re.search(r"oneDNN (v[\w.]+)", config)
    return blas, dnn[1] if dnn else ""


@functools.cache
def _build() -> tuple[str, str, str]:
    import torch

    blas, onednn = library_versions(torch.__config__.show())
    return torch.__version__, blas, onednn


def current(device: str = "cpu") -> Numerics:
    """The numerics of this process as it is now (threads and switches as the job set them)."""
    import torch

    version, blas, onednn = _build()
    pins = {k: os.environ[k] for k in PIN_VARIABLES if os.environ.get(k)}
    gpu = cuda = cudnn = None
    cudnn_det = cudnn_bench = tf32 = None
    if device.startswith("cuda") and torch.cuda.is_available():
        gpu = torch.cuda.get_device_name(torch.device(device))
        cuda = torch.version.cuda
        cudnn_version = torch.backends.cudnn.version()
        cudnn = str(cudnn_version) if cudnn_version is not None else None
        cudnn_det = bool(torch.backends.cudnn.deterministic)
        cudnn_bench = bool(torch.backends.cudnn.benchmark)
        tf32 = bool(torch.backends.cuda.matmul.allow_tf32)
    return Numerics(
        device=device.split(":")[0],
        cpu_capability=torch.backends.cpu.get_cpu_capability(),
        hardware_isa=hardware_isa(),
        pins=pins,
        torch=version,
        blas=blas,
        onednn=onednn,
        threads=torch.get_num_threads(),
        deterministic=torch.are_deterministic_algorithms_enabled(),
        gpu=gpu,
        cuda=cuda,
        cudnn=cudnn,
        cudnn_deterministic=cudnn_det,
        cudnn_benchmark=cudnn_bench,
        tf32_matmul=tf32,
        cpu_vendor=cpu_vendor(),
    )


def evaluated(run: Callable[[], list[dict[str, Any]]], device: str) -> list[dict[str, Any]]:
    """An evaluation's records, stamped with its numerics. The evaluation sets its own
    switches first, so what a record says of them does not depend on what ran before in
    the process (training turns deterministic algorithms on); the stamp is taken after the
    run, with the threads it computed with."""
    deterministic_kernels()
    return stamp(run(), current(device))


def deterministic_kernels() -> None:
    """`torch.use_deterministic_algorithms(True)` without its import of the compiler's
    configuration (torch._inductor and torch._dynamo: 0.7 s of every job's process start,
    for a flag that only compiled code reads). Once that configuration is loaded, the
    public call sets it too."""
    import sys

    import torch

    if "torch._inductor.config" in sys.modules:
        torch.use_deterministic_algorithms(True)
    else:
        torch._C._set_deterministic_algorithms(True, warn_only=False)


def stamp(records: list[dict[str, Any]], numerics: Numerics) -> list[dict[str, Any]]:
    """Every record with the class and the details of the numerics that produced it."""
    cls, details = numerics.numerics_class, numerics.to_json()
    for rec in records:
        rec["numerics_class"] = cls
        rec["numerics"] = details
    return records


def env_choice(
    variable: str, allowed: tuple[str, ...], environ: dict[str, str] | None = None
) -> str:
    """`variable` of `environ` (default this process's environment), one of `allowed`, whose
    first is the default; any other value is refused with the allowed ones."""
    env = os.environ if environ is None else environ
    value = env.get(variable, allowed[0]).strip().lower() or allowed[0]
    if value not in allowed:
        raise ValueError(f"{variable}={value!r}: allowed {', '.join(allowed)}")
    return value


def mode(environ: dict[str, str] | None = None) -> str:
    """The numerics mode this process runs jobs in (`INTACT_NUMERICS`, default portable)."""
    return env_choice(MODE_VARIABLE, MODES, environ)


def pin_portable(environ: dict[str, str] | None = None) -> bool:
    """Sets the portable pins in `environ` (default: this process's environment) where the
    mode is portable and the CPU has AVX2; a pin the user set stays. Call it before torch is
    imported: the libraries read them once, when they load. Returns whether it pinned."""
    env = os.environ if environ is None else environ
    if mode(env) != "portable" or hardware_isa() not in ("avx2", "avx512"):
        return False
    for key, value in PORTABLE_PINS.items():
        env.setdefault(key, value)
    return True


def planned_class(environ: dict[str, str] | None = None) -> str | None:
    """The class a native-mode driver puts into its CPU jobs' ids (its own: the pins set,
    else the hardware's kernels), found without importing torch; None in portable mode,
    whose class is the same everywhere and is not written into ids."""
    env = os.environ if environ is None else environ
    if mode(env) == "portable":
        return None
    isa = hardware_isa()
    aten = env.get("ATEN_CPU_CAPABILITY", isa)
    pins = {k: env[k] for k in PIN_VARIABLES if env.get(k)}
    return Numerics(
        device="cpu", cpu_capability=aten, hardware_isa=isa, pins=pins, cpu_vendor=cpu_vendor()
    ).numerics_class


def expected_class(config: dict[str, Any]) -> str:
    """The class a CPU job of `config` must be computed with."""
    return str(config.get("numerics_class") or PORTABLE_CLASS)


def check(config: dict[str, Any], device: str) -> Numerics:
    """This process's numerics, refused when a CPU job's id asks for another class."""
    here = current(device)
    if here.device != "cpu":
        return here  # a GPU job's class is recorded; its id has its device
    want = expected_class(config)
    if here.numerics_class != want:
        pins = " ".join(f"{k}={v}" for k, v in PORTABLE_PINS.items())
        how = (
            f"start the process through `intact` or with {pins} set before Python imports "
            f"torch, or run the matrix with {MODE_VARIABLE}=native"
            if want == PORTABLE_CLASS
            else "run it on a node of that class, or plan it again from this one"
        )
        raise NumericsMismatch(
            f"the job's id asks for numerics {want}; this process computes with "
            f"{here.numerics_class} (kernels {here.cpu_capability}, pins {here.pins or 'none'}): "
            f"{how}"
        )
    return here
