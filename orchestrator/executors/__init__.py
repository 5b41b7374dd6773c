"""The executors room: what runs a matrix's job graph against a store (the serial and the Ray
executor, the job bodies a worker runs, the contract they keep in `base`), and the registry
of executors by name that a matrix's `executor: {NAME: {OPTIONS}}` picks from. It may import
the matrix room (the graph it runs), the store room (what is done, where outputs go),
tracking, monitor and devices (what it reports to and runs on) and the science room's kind
interface (what a job computes); never the commands, which import it.

The registry holds each executor's options model (a small frozen pydantic model, checked
against the matrix's lines) and how to build it; Ray is imported only when the Ray
executor runs, so choosing, validating or listing executors costs nothing."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from orchestrator.matrix.spec import (
    Executor as ExecutorBlock,
)
from orchestrator.matrix.spec import (
    Lines,
    LoadedMatrix,
    MatrixError,
    Origins,
    problem_at,
    raise_all,
)

if TYPE_CHECKING:
    from orchestrator.executors.base import Executor


class Options(BaseModel):
    """An executor's options as a matrix writes them: unknown keys are an error."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class SerialOptions(Options):
    """The serial executor takes no options: `executor: {serial: {}}`."""


class RayOptions(Options):
    address: str | None = None  # None: a local Ray on 127.0.0.1 with this machine's CPUs
    num_cpus: int | None = Field(None, ge=1)


@dataclass(frozen=True)
class Registered:
    """One executor of the registry: its options model and how to build it from them."""

    name: str
    options: type[Options]
    build: Callable[[Any], Executor]


EXECUTORS: dict[str, Registered] = {}


def register_executor(name: str, options: type[Options], build: Callable[[Any], Executor]) -> None:
    """Adds (or replaces) an executor a matrix may name as `executor: {name: {...}}`."""
    EXECUTORS[name] = Registered(name, options, build)


def _serial(_: SerialOptions) -> Executor:
    from orchestrator.executors.serial import SerialExecutor

    return SerialExecutor()


def _ray(options: RayOptions) -> Executor:
    from orchestrator.executors.ray_executor import RayExecutor

    return RayExecutor(address=options.address, num_cpus=options.num_cpus)


register_executor("serial", SerialOptions, _serial)
register_executor("ray", RayOptions, _ray)


def names() -> str:
    return ", ".join(sorted(EXECUTORS))


def executor_for(name: str, options: Mapping[str, Any] | None = None) -> Executor:
    """A registered executor built from plain options; a `ValueError` names what is wrong
    (an unknown name, a bad option)."""
    if name not in EXECUTORS:
        raise ValueError(f"unknown executor {name!r} (executors: {names()})")
    entry = EXECUTORS[name]
    try:
        return entry.build(entry.options.model_validate(dict(options or {})))
    except ValidationError as exc:
        why = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors())
        raise ValueError(f"executor {name}: {why}") from None


def block_problems(
    block: ExecutorBlock, file: str, lines: Lines, origins: Origins
) -> tuple[Options | None, list[MatrixError]]:
    """A matrix's `executor:` block checked against the registry: its options, or the
    problems at the file, line and key of what is wrong (`load_matrix` reports them with
    the matrix's other problems)."""
    name, raw = block.name, block.options

    def at(path: tuple[str | int, ...], problem: str, allowed: str = "") -> MatrixError:
        return problem_at(file, lines, origins, path, problem, allowed)

    if name not in EXECUTORS:
        return None, [at(("executor", name), f"unknown executor {name!r}", names())]
    entry = EXECUTORS[name]
    try:
        return entry.options.model_validate(raw), []
    except ValidationError as exc:
        fields = ", ".join(entry.options.model_fields) or "none"
        return None, [
            at(("executor", name, *e["loc"]), "unknown key", fields)
            if e["type"] == "extra_forbidden"
            else at(("executor", name, *e["loc"]), f"{e['msg'].lower()}, got {e.get('input')!r}")
            for e in exc.errors()
        ]


def matrix_options(loaded: LoadedMatrix) -> tuple[str, Options]:
    """The matrix's executor and its checked options (a `MatrixError` where they are bad:
    a matrix loaded before an executor was unregistered)."""
    block = loaded.spec.executor
    options, problems = block_problems(block, str(loaded.path), loaded.lines, loaded.origins)
    raise_all(problems)
    assert options is not None
    return block.name, options


def matrix_executor(
    loaded: LoadedMatrix, name: str | None = None, overrides: Mapping[str, Any] | None = None
) -> Executor:
    """The executor a run of `loaded` uses: the matrix's own (its block checked even when
    another is chosen: a matrix is valid or not as written), or the registered executor
    `name` (with the matrix's options if the matrix names the same one, its defaults
    otherwise), with `overrides` over its options (a command line's). A bad name or
    override raises `ValueError`."""
    own, options = matrix_options(loaded)
    chosen = name or own
    if chosen not in EXECUTORS:
        raise ValueError(f"unknown executor {chosen!r} (executors: {names()})")
    base = options.model_dump(exclude_unset=True) if chosen == own else {}
    extra = {k: v for k, v in (overrides or {}).items() if v is not None}
    unknown = sorted(set(extra) - set(EXECUTORS[chosen].options.model_fields))
    if unknown:
        raise ValueError(f"the {chosen} executor takes no option {', '.join(unknown)}")
    return executor_for(chosen, {**base, **extra})
