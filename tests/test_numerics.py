"""Records say which numerics computed them (issue 28, item 1): the kernel set each library
ran, the library builds, threads and determinism switches, and a class whose members can
agree byte for byte; tables never pool two classes in a cell."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pyarrow as pa
import pytest

from intact import numerics
from intact.numerics import Numerics, hardware_isa, library_versions
from results import ResultsError, load

AVX512_FLAGS = "flags\t\t: fpu sse avx avx2 fma avx512f avx512bw avx512vl avx512dq\n"
AVX2_FLAGS = "processor\t: 0\nflags\t\t: fpu sse avx avx2 fma\n"


def test_the_hardware_isa_is_the_widest_set_aten_could_use():
    assert hardware_isa(AVX512_FLAGS) == "avx512"
    assert hardware_isa(AVX2_FLAGS) == "avx2"
    assert hardware_isa("flags : fpu sse avx avx512f\n") == "default"  # no avx2: no AVX2 level
    assert hardware_isa("flags : fpu sse avx2\n") == "default"  # AVX2 level needs fma too


def test_the_library_builds_are_read_from_torch_configuration():
    import torch

    blas, onednn = library_versions(torch.__config__.show())
    assert blas and onednn.startswith("v")
    cfg = "  - Intel(R) oneAPI Math Kernel Library Version 2024.2-Product Build 20240605 for x\n"
    cfg += "  - Intel(R) MKL-DNN v3.12.0 (Git Hash 80af)\n"
    assert library_versions(cfg) == ("mkl 2024.2-Product Build 20240605", "v3.12.0")
    assert library_versions("Build settings: BLAS_INFO=open, LAPACK") == ("open", "")


def _cpu(**kw) -> Numerics:
    return Numerics(device="cpu", cpu_capability="AVX2", hardware_isa="avx2", **kw)


def test_the_class_names_each_library_kernel_set_and_only_those():
    portable = _cpu(pins=dict(numerics.PORTABLE_PINS))
    assert portable.numerics_class == numerics.PORTABLE_CLASS == "cpu/avx2"
    assert _cpu(pins=dict(numerics.PORTABLE_PINS), threads=2, torch="x").numerics_class == (
        "cpu/avx2"
    )  # details, not class
    # unpinned MKL chooses its path by vendor too: an AMD and an Intel AVX2 CPU differ
    amd = _cpu(cpu_vendor="amd").numerics_class
    assert amd == "cpu/aten-avx2+mkl-auto-amd-avx2+dnnl-avx2"
    assert _cpu(cpu_vendor="intel").numerics_class != amd
    default = Numerics(device="cpu", cpu_capability="DEFAULT", hardware_isa="avx512")
    assert default.numerics_class == "cpu/aten-default+mkl-auto-avx512+dnnl-avx512"
    pinned = Numerics(
        device="cpu", cpu_capability="DEFAULT", hardware_isa="avx512",
        pins={"MKL_CBWR": "COMPATIBLE", "DNNL_MAX_CPU_ISA": "DEFAULT"},
    )  # fmt: skip
    # the same pins on an AVX2 machine are the same class
    assert pinned.numerics_class == "cpu/aten-default+mkl-compatible+dnnl-default"
    assert (
        pinned.numerics_class
        == Numerics(
            device="cpu", cpu_capability="DEFAULT", hardware_isa="avx2", pins=pinned.pins
        ).numerics_class
    )
    gpu = Numerics(device="cuda", cpu_capability="AVX2", hardware_isa="avx2", gpu="H100",
                   cuda="12.8", cudnn="91000", tf32_matmul=False)  # fmt: skip
    assert gpu.numerics_class == "cuda/H100/cuda-12.8/cudnn-91000"


def test_this_process_reports_its_kernel_set_threads_and_switches():
    import torch

    n = numerics.current("cpu")
    assert n.cpu_capability == torch.backends.cpu.get_cpu_capability()
    assert n.threads == torch.get_num_threads()
    assert n.deterministic == torch.are_deterministic_algorithms_enabled()
    assert json.loads(n.to_json())["cpu_capability"] == n.cpu_capability


def test_a_pinned_process_reports_the_pinned_kernels():
    """ATEN_CPU_CAPABILITY=default is read by torch at import: the child's class says it."""
    env = {k: v for k, v in os.environ.items() if k not in numerics.PIN_VARIABLES}
    env["ATEN_CPU_CAPABILITY"] = "default"
    code = "from intact import numerics; print(numerics.current('cpu').to_json())"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True, timeout=120)  # fmt: skip
    child = json.loads(out.stdout.strip().splitlines()[-1])
    assert child["cpu_capability"] == "DEFAULT"
    assert child["pins"] == {"ATEN_CPU_CAPABILITY": "default"}
    here = numerics.current("cpu")
    assert Numerics(**child).numerics_class != here.numerics_class


@pytest.fixture(scope="module")
def smoke_cell(tmp_path_factory):
    """A smoke-preset TwoRoom dataset and the last checkpoint of a cell trained on it (read
    only: a test that edits checkpoints trains its own)."""
    from intact.jobs import dataset_job, train_job

    root = tmp_path_factory.mktemp("smoke")
    dataset_job(root / "data", preset="smoke", seed=0)
    res = train_job(out_dir=root / "ckpt", dataset_dir=root / "data", preset="smoke", seed=0)
    return root / "data", res.checkpoints[-1].path


def test_every_record_of_an_evaluation_carries_its_numerics(smoke_cell):
    from intact.builtin_kinds import EVALUATE
    from intact.jobs import evaluate_job

    data, ckpt = smoke_cell
    recs = evaluate_job(checkpoint=ckpt, dataset_dir=data, planner="direct", episodes=2,
                        threads=1)  # fmt: skip
    here = numerics.current("cpu")
    assert recs and {r["numerics_class"] for r in recs} == {here.numerics_class}
    details = json.loads(recs[0]["numerics"])
    assert details["threads"] == 1 and details["cpu_capability"] == here.cpu_capability
    config = {"task": recs[0]["task"], "planner": "direct", "episodes": 2}
    via_kind = EVALUATE.run(config, checkpoint=ckpt, dataset_dir=data, threads=1)
    assert {r["numerics_class"] for r in via_kind} == {here.numerics_class}


def test_the_schema_declares_the_columns_and_tables_keep_classes_apart():
    from orchestrator.store.records import records_schema
    from results.columns import PROTOCOL

    assert records_schema().field("numerics_class").type == pa.string()
    assert records_schema().field("numerics").type == pa.string()
    assert "numerics_class" in PROTOCOL
    rows = [
        dict(task="a", objective="g", planner="direct", train_seed=s, eval_seed=0, episode=i,
             start_id=i, goal_id=i + 1, success=i < 5 + s, epoch=1, protocol="official",
             numerics_class=cls)
        for cls in ("cpu/avx2", "cpu/avx512") for s in (0, 1) for i in range(10)
    ]  # fmt: skip
    with pytest.raises(ResultsError, match=r"numerics_class"):
        load(rows).table()
    apart = load(rows).table(rows=("numerics_class",), columns=("task",))
    assert apart.cell(("cpu/avx2",), ("a",)).mean == pytest.approx(55.0)


# -- the portable mode ------------------------------------------------------------------------
_DRAWS = """
import hashlib, json, torch
from intact import numerics
g = torch.Generator().manual_seed(0)
a = torch.randn(257, 384, generator=g)
b = torch.rand(384, 96, generator=g)
x = torch.rand(8, 3, 32, 32, generator=g)
torch.manual_seed(0)
conv = torch.nn.Conv2d(3, 16, 8, 8)
out = [a, a @ b, torch.softmax(a, 1), torch.nn.functional.gelu(a), conv(x)]
digest = hashlib.sha256(b"".join(t.detach().numpy().tobytes() for t in out)).hexdigest()
print(json.dumps({"digest": digest, "class": numerics.current("cpu").numerics_class}))
"""


def _draws(pins: dict[str, str]) -> dict[str, str]:
    """Normal draws, a matmul, softmax, GELU and a patch convolution in a fresh process whose
    libraries load under `pins` alone."""
    env = {k: v for k, v in os.environ.items() if k not in numerics.PIN_VARIABLES}
    env.pop(numerics.MODE_VARIABLE, None)
    env.update(pins)
    out = subprocess.run([sys.executable, "-c", _DRAWS], env=env, capture_output=True,
                         text=True, check=True, timeout=120)  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_pinned_kernels_give_the_bytes_of_the_forced_capability():
    """On this machine: the portable pins give the bytes of every library forced to AVX2 by
    hand; unpinned is another class (MKL's own choice); the lowest kernel set is another
    class with other bytes (so a pin takes effect)."""
    if numerics.hardware_isa() not in ("avx2", "avx512"):
        pytest.skip("the portable pins need an x86 CPU with AVX2")
    env: dict[str, str] = {}
    assert numerics.pin_portable(env) and env == numerics.PORTABLE_PINS
    pinned = _draws(env)
    forced = _draws({"ATEN_CPU_CAPABILITY": "avx2", "MKL_CBWR": "AVX2",
                     "DNNL_MAX_CPU_ISA": "AVX2"})  # fmt: skip
    assert pinned == forced and pinned["class"] == numerics.PORTABLE_CLASS
    native = _draws({})
    assert native["class"] != pinned["class"]  # unpinned MKL is a class of its own
    if numerics.hardware_isa() == "avx2":
        # these forward kernels are the same here (training's are not: see the README)
        assert native["digest"] == pinned["digest"]
    lowest = _draws({"ATEN_CPU_CAPABILITY": "default", "MKL_CBWR": "COMPATIBLE",
                     "DNNL_MAX_CPU_ISA": "SSE41"})  # fmt: skip
    assert lowest["class"] == "cpu/aten-default+mkl-compatible+dnnl-sse41"
    assert lowest["digest"] != pinned["digest"]


def test_a_pin_the_user_set_stays_and_native_mode_pins_nothing():
    env = {"MKL_CBWR": "AVX512"}
    numerics.pin_portable(env)
    assert env["MKL_CBWR"] == "AVX512" and env["ATEN_CPU_CAPABILITY"] == "avx2"
    native = {numerics.MODE_VARIABLE: "native"}
    assert not numerics.pin_portable(native) and set(native) == {numerics.MODE_VARIABLE}
    with pytest.raises(ValueError, match="INTACT_NUMERICS='fast': allowed portable, native"):
        numerics.mode({numerics.MODE_VARIABLE: "fast"})


def test_a_job_asking_for_another_class_is_refused():
    here = numerics.current("cpu").numerics_class
    assert numerics.check({"numerics_class": here}, "cpu").numerics_class == here
    with pytest.raises(numerics.NumericsMismatch, match=r"asks for numerics cpu/avx512-elsewhere"):
        numerics.check({"numerics_class": "cpu/avx512-elsewhere"}, "cpu")


def test_native_mode_puts_the_driver_class_into_every_id(monkeypatch):
    from pathlib import Path

    from orchestrator.matrix.graph import expand
    from orchestrator.matrix.load import load_matrix

    spec = load_matrix(Path(__file__).resolve().parent.parent / "matrices" / "laptop.yaml").spec
    portable = expand(spec, "code")
    monkeypatch.setenv(numerics.MODE_VARIABLE, "native")
    monkeypatch.setenv("ATEN_CPU_CAPABILITY", "avx512")
    native = expand(spec, "code")
    assert native.datasets[0].id == portable.datasets[0].id  # data is not torch's
    assert native.trains[0].id != portable.trains[0].id
    assert native.trains[0].config["numerics_class"].startswith("cpu/aten-avx512")
    assert native.evals[0].config["numerics_class"] == native.trains[0].config["numerics_class"]
    assert "numerics_class" not in portable.trains[0].config


def test_checkpoints_carry_their_class_and_no_cell_continues_on_another(tmp_path):
    import torch

    from intact.builtin_kinds import TRAIN
    from intact.jobs import dataset_job, train_job
    from intact.train import load_checkpoint

    dataset_job(tmp_path / "data", preset="smoke", seed=0)
    res = train_job(out_dir=tmp_path / "ckpt", dataset_dir=tmp_path / "data", preset="smoke",
                    seed=0)  # fmt: skip
    _, meta = load_checkpoint(res.checkpoints[-1].path)
    assert meta["numerics_class"] == numerics.current("cpu").numerics_class
    # the committed epochs say another class: the next process is refused before a step
    first = res.checkpoints[0].path
    blob = torch.load(first, weights_only=True)
    blob["meta"] = json.dumps({**json.loads(blob["meta"]), "numerics_class": "cpu/other"})
    torch.save(blob, first)
    config = {"objective": "goal_intact", "preset": "smoke", "seed": 0}
    with pytest.raises(numerics.NumericsMismatch, match="never continues on another class"):
        TRAIN.run(config, out_dir=tmp_path / "ckpt", dataset_dirs={"tworoom": tmp_path / "data"})


def test_the_cost_benchmark_runs_at_its_smallest_size(capsys):
    from benchmarks import numerics_cost

    numerics_cost.main(["--rounds", "1", "--steps", "1", "--solves", "1",
                        "--modes", "native,portable"])  # fmt: skip
    lines = capsys.readouterr().out.splitlines()
    portable = next(ln for ln in lines if ln.startswith("portable"))
    assert "cpu/avx2" in portable
    if numerics.hardware_isa() == "avx2":
        assert portable.endswith("(as native)")


def test_an_evaluation_records_the_same_switches_whatever_ran_before_it(smoke_cell):
    """A record must not depend on the process's history: an evaluation turns on the
    deterministic algorithms training turns on, so a Ray worker that trained nothing and an
    audit that trained first write the same `numerics`."""
    import torch

    from intact.jobs import evaluate_job

    data, ckpt = smoke_cell
    torch.use_deterministic_algorithms(False)  # a fresh worker's state
    kw = {"checkpoint": ckpt, "dataset_dir": data, "planner": "direct", "episodes": 2,
          "threads": 1}  # fmt: skip
    first = evaluate_job(**kw)
    second = evaluate_job(**kw)  # after a job that left the switch on
    assert json.loads(first[0]["numerics"])["deterministic"] is True
    assert [r["numerics"] for r in first] == [r["numerics"] for r in second]


def test_deterministic_kernels_switch_on_without_loading_the_compiler():
    """A job's process turns deterministic kernels on without importing torch._dynamo (a
    second of every evaluation worker's start); where the compiler's configuration is loaded,
    its flag follows."""
    code = (
        "import sys, torch\n"
        "from intact import numerics\n"
        "numerics.deterministic_kernels()\n"
        "print(torch.are_deterministic_algorithms_enabled(), 'torch._dynamo' in sys.modules)\n"
        "import torch._inductor.config as c\n"
        "c.deterministic = False\n"
        "numerics.deterministic_kernels()\n"
        "print(c.deterministic)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.split() == ["True", "False", "True"], done.stdout + done.stderr
