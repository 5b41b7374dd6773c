"""Which torch device a job runs on: the one its resources hold, never a silent CPU.

A job that declares `gpus > 0` is placed by Ray on a node with GPUs, and Ray narrows
`CUDA_VISIBLE_DEVICES` to the ones it assigned, so such a job trains and evaluates on
`cuda` (its first visible device). A job that holds GPUs but whose process sees no CUDA (a
CPU build of torch on the GPU node, a driver problem) fails with that message instead of
running for hours on the CPU. The device is part of a GPU job's id: a checkpoint trained on
a GPU does not have a CPU checkpoint's bytes.
"""

from __future__ import annotations

import os


def held_device(gpus: float) -> str:
    """The device string a job holding `gpus` is handed: "cuda" with GPUs, else "cpu"."""
    return "cuda" if gpus > 0 else "cpu"


def usable_device(gpus: float) -> str:
    """`held_device(gpus)`, checked in the process that will use it."""
    device = held_device(gpus)
    if device == "cuda":
        import torch

        if not torch.cuda.is_available():
            raise RuntimeError(
                f"this job holds {gpus:g} GPU(s) but its process sees no CUDA device "
                f"(torch {torch.__version__}, CUDA_VISIBLE_DEVICES="
                f"{os.environ.get('CUDA_VISIBLE_DEVICES')!r}): install a CUDA build of torch "
                "on the GPU nodes, or declare gpus: 0"
            )
    return device
