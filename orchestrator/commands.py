"""The matrix commands of `intact`: run, plan, status, search and audit, and the matrix
source the results commands read a matrix's records and training cells through. Each
command is a function of this module (`register` only adds them to an application), so a
test can import and invoke one alone; the executor a run uses is chosen in one place,
`choose_executor`, through the executors' registry.

Bad input raises `MatrixError` or `typer.BadParameter`; the console script turns either into
lines on stderr and exit code 2, so no command here prints an error of its own.

The matrix language, the store and the executors (pydantic, Arrow, DuckDB) are imported
inside the commands, so `intact --help` builds this module's commands without them.
`run` and `search` take `-q` (errors and the final table only) and `-v` (a line per stage
and finished job, on a terminal too, and the debug log of intact's own modules)."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from intact.contract import REPORT_DIR

if TYPE_CHECKING:
    from orchestrator.executors.base import Executor, RunOptions
    from orchestrator.matrix.graph import JobGraph
    from orchestrator.matrix.resolve import ResolvedMatrix
    from orchestrator.matrix.spec import LoadedMatrix
    from orchestrator.monitor import RunProgress
    from orchestrator.status import MatrixState
    from orchestrator.store import Store
    from orchestrator.tracking import Tracker

MatrixArg = Annotated[Path, typer.Argument(help="The matrix YAML file.")]
# Text, not a Path: a store may be a URI (`s3://bucket/prefix`), which a Path would mangle.
StoreOpt = Annotated[
    str | None,
    typer.Option(help="Store directory or s3://bucket/prefix URI (default: the matrix's)."),
]

# What `intact run` calls when a run ends: print the matrix's table (the results room's).
AfterRun = Callable[[Path, str | None], None]
AddressOpt = Annotated[
    str | None, typer.Option(help="Ray cluster address (default: the matrix's executor).")
]
LocalOpt = Annotated[bool, typer.Option(help="Serial in-process executor, no Ray.")]
ExecutorOpt = Annotated[
    str | None, typer.Option(help="A registered executor by name (default: the matrix's).")
]
# (confirmation matrix, store, candidate names best first, planner setting) -> paired tests
AfterConfirm = Callable[[Path, str | None, list[str], str], None]
# `intact plan --power`: the results room plans the design (`results.power`) from a pilot
PowerHook = Callable[[Path, str | None, Any], None]
# `decide:` matrices: the results room tests the looks so far (`results.sequential`)
DecideHook = Callable[[Path, str | None, dict[str, Any]], list[dict[str, Any]]]
QuietOpt = Annotated[
    bool, typer.Option("--quiet", "-q", help="Print only errors and the final table.")
]
VerboseOpt = Annotated[
    bool,
    typer.Option(
        "--verbose",
        "-v",
        help="Also a line per stage and finished job (on a terminal too) and the debug log "
        "of intact's own modules.",
    ),
]
# The loggers `-q` and `-v` set: intact's own modules (a library's are left as they are).
OWN_LOGGERS: tuple[str, ...] = ("intact", "orchestrator", "results")
logger = logging.getLogger(__name__)


def _code() -> str:
    from intact.provenance import code_identity

    return code_identity()


@dataclass(frozen=True)
class MatrixRecords:
    """A matrix's records in its store (`results.commands.MatrixRecords`)."""

    sources: list[str] | Any
    name: str
    about: list[str]
    report_dir: Path
    empty_reason: str = ""
    jobs: frozenset[str] | None = None  # the ids to keep from parts other matrices share
    audit: Path | None = None  # the store's latest `intact audit` file, for the report
    decide: dict[str, Any] | None = None  # a decide: matrix's log of looks, for the report


@dataclass
class Opened:
    """A validated matrix with its store, the code identity and the expanded graph."""

    loaded: LoadedMatrix
    store: Store
    code: str
    graph: JobGraph = field(init=False)

    def __post_init__(self) -> None:
        from orchestrator.matrix.graph import expand_matrix

        self.graph = expand_matrix(self.loaded, self.code)


def open_matrix(matrix: Path, store: str | Path | None) -> Opened:
    """A matrix with its store opened for reading: nothing is written. Its `executor:`
    block is checked too (a matrix is valid or not as written)."""
    from orchestrator.executors import matrix_options
    from orchestrator.matrix.load import load_matrix
    from orchestrator.store import Store

    loaded = load_matrix(matrix)
    matrix_options(loaded)
    return Opened(loaded, Store(store or loaded.spec.store_path, create=False), _code())


class StoreMatrices:
    """The results room's `MatrixSource`: a matrix's records and cells, read from its store."""

    def records(self, matrix: Path, store: str | None) -> MatrixRecords:
        o = open_matrix(matrix, store)
        return matrix_records(o)

    def decide_ask(self, matrix: Path) -> dict[str, Any] | None:
        from orchestrator import decide
        from orchestrator.matrix.load import load_matrix

        loaded = load_matrix(matrix)
        if loaded.spec.decide is None:
            return None
        return decide.ask(loaded, decide.ladder(loaded).looks)

    def cells(self, matrix: Path, store: str | None) -> list[tuple[str, int, Path]]:
        from orchestrator.executors.remote import metrics_file

        o = open_matrix(matrix, store)
        return [
            (str(t.axes["objective"]), int(t.axes["seed"]), metrics_file(o.store, t.id))
            for t in o.graph.trains
        ]

    def rows(self, matrix: Path, store: str | None, kind: str) -> Any:
        from intact.kinds import CHECKPOINT_KINDS
        from orchestrator.store.lookup import CheckpointLookup

        if kind not in CHECKPOINT_KINDS:
            raise typer.BadParameter(
                f"--metrics {kind}: no such file, and no checkpoint kind of that name "
                f"(kinds: {', '.join(sorted(CHECKPOINT_KINDS))})"
            )
        o = open_matrix(matrix, store)
        checkpoint = CheckpointLookup(o.store)
        ids = {
            s.job(ck[1], o.code).id
            for s in o.graph.slots
            if s.kind == kind and (ck := checkpoint(s.train_id, s.epoch)) is not None
        }
        return o.store.read_rows(kind, ids & o.store.done_rows(kind))

    def store_records(self, uri: str) -> MatrixRecords:
        from orchestrator.store import Store
        from orchestrator.store.objstore import display

        st = Store(uri, create=False)
        where = display(st.root)
        about = [f"store `{where}`"]
        report_dir = Path(REPORT_DIR) / where.rstrip("/").rsplit("/", 1)[-1]
        done = st.done_evals()
        if not done:
            return MatrixRecords([], "", about, report_dir, f"no records in {where}")
        return MatrixRecords(st.read_records(done), f"{where}/records", about, report_dir)


def matrix_records(o: Opened) -> MatrixRecords:
    """This matrix's records only (a store may hold several matrices' and code versions'),
    with the store's latest audit file."""
    import pyarrow.fs as pafs

    from orchestrator.audit import audit_dir, latest_audit
    from orchestrator.executors.base import matrix_eval_ids

    st = o.store
    about = [f"matrix `{o.loaded.spec.name}` ({o.loaded.path})", f"store `{st.root}`"]
    # a report is files to open: beside a local store, in ./report/<matrix> for a bucket
    report_dir = Path(st.root) / REPORT_DIR if st.local else Path(REPORT_DIR) / o.loaded.spec.name
    done = st.done_evals()
    ids = matrix_eval_ids(o.graph, st, o.code) & done
    audit = latest_audit(audit_dir(st, o.loaded.spec.name))
    log = None
    if o.loaded.spec.decide is not None:
        from orchestrator.decide import read_log

        log = read_log(st, o.loaded.spec.name)
    if not ids:
        other = len(done)
        hint = (
            f" ({other} evaluation files in the store belong to other matrices or code "
            "versions: job ids include the code version, so edited code runs anew)"
            if other
            else ""
        )
        return MatrixRecords([], "", about, report_dir, f"no records yet for this matrix{hint}")
    name = f"{st.root}/records"
    if isinstance(st.fs, pafs.LocalFileSystem):
        files, shared = st.record_files(ids)  # compacted parts, and the per-job files
        keep = frozenset(ids) if shared else None
        return MatrixRecords(files, name, about, report_dir, jobs=keep, audit=audit,
                             decide=log)  # fmt: skip
    return MatrixRecords(st.read_records(ids), name, about, report_dir, audit=audit, decide=log)


def _state(o: Opened) -> MatrixState:
    from orchestrator.status import matrix_state

    epochs = {t.id: o.loaded.blocks[t.block].train.epochs for t in o.graph.trains}
    return matrix_state(o.graph, o.store, o.code, epochs)


def _data_table(blocks: tuple[ResolvedMatrix, ...]) -> Table:
    """The size of every dataset the matrix generates, as its preset (or `data.episodes`)
    sets it for that task: a paper-size run shows the public datasets' sizes here."""
    table = Table(title="datasets", title_justify="left")
    for col in ("task", "preset", "episodes", "max steps", "px", "split"):
        table.add_column(col, justify="left" if col in ("task", "preset") else "right")
    rows: dict[tuple[str, ...], None] = {}
    for m in blocks:
        for task, d in m.data.items():
            split = "/".join(f"{f:g}" for f in d.split)
            row = (task, m.preset.name, f"{d.episodes:,}", str(d.max_steps), str(d.resolution))
            rows.setdefault((*row, split), None)
    for row in rows:
        table.add_row(*row)
    return table


def estimates(o: Opened, state: MatrixState) -> dict[str, float | None]:
    """Core-hours per kind of what is still to run, from each kind's own cost estimate;
    None where a job's kind has no measured cost."""
    from intact.builtin_kinds import DATASET, TRAIN
    from intact.kinds import CHECKPOINT_KINDS
    from orchestrator.matrix.graph import eval_core_s, steps_per_epoch

    hours: dict[str, float | None] = {"dataset": 0.0, "train": 0.0, "evaluate": 0.0}

    def add(kind: str, core_s: float | None) -> None:
        if core_s is None or hours[kind] is None:
            hours[kind] = None
        else:
            hours[kind] = hours[kind] + core_s / 3600  # type: ignore[operator]

    for ds in state.open_datasets:
        add("dataset", DATASET.core_s(ds.config))
    done_cells = {c.train_id: c for c in state.cells}
    for tr in o.graph.trains:
        m = o.loaded.blocks[tr.block]
        cell = done_cells.get(tr.id)
        left = m.train.epochs - (cell.epochs_done if cell else 0)
        if not (cell and cell.done) and left > 0:
            add("train", TRAIN.core_s(m.preset.name, steps_per_epoch(m, tr) * left))
    eval_cost = eval_core_s(o.loaded.blocks)
    for s in state.open_evals:
        add("evaluate", eval_cost(s))
    for ks in state.open_slots:  # a registered kind estimates its own jobs
        hours.setdefault(ks.kind, 0.0)
        ctx = o.loaded.blocks[ks.block].kinds[ks.kind].context
        add(ks.kind, CHECKPOINT_KINDS[ks.kind].core_s(ks.config, ctx))
    return hours


def _kinds_table(title: str, state: MatrixState, hours: dict[str, float | None]) -> Table:
    table = Table(title=title, title_justify="left")
    for col in ("kind", "jobs", "done", "failed", "to run", "est. core-h to run"):
        table.add_column(col, justify="left" if col == "kind" else "right")
    for kind, k in state.kinds.items():
        h = hours.get(kind)
        est = "not measured" if h is None else f"{h:.2f}"
        table.add_row(kind, str(k.total), str(k.done), str(k.failed), str(k.to_run), est)
    return table


@dataclass(frozen=True)
class Hooks:
    """What the commands print to and call when they end, from the composition root
    (`cli.main`): the console, the table a run ends with (`after_run`), the paired tests
    of a search's confirmation (`after_confirm`). It travels in typer's `ctx.obj`; a
    command invoked without one (a test's app) prints to a console of its own."""

    console: Console = field(default_factory=Console)
    after_run: AfterRun | None = None
    after_confirm: AfterConfirm | None = None
    power: PowerHook | None = None
    decide: DecideHook | None = None

    @staticmethod
    def of(ctx: typer.Context) -> Hooks:
        found = ctx.find_object(Hooks)
        return found if found is not None else Hooks()


def _run_decided(
    hooks: Hooks, matrix: Path, store: str | None, loaded: LoadedMatrix, chosen: Executor,
    st: Store, options: RunOptions, level: int,
) -> Any:  # fmt: skip
    """A `decide:` matrix rung by rung (`orchestrator.decide`): after each, the looks so far
    are tested and the next rung runs only what an open comparison needs."""
    from collections import Counter

    from orchestrator import decide
    from orchestrator.executors.base import RunReport, Schedule

    if hooks.decide is None:
        raise typer.BadParameter("a decide: matrix needs the results room (run it through "
                                 "`intact`)")  # fmt: skip
    assert loaded.spec.decide is not None
    code = _code()
    decided_at: dict[str, int] = {}
    ran: Counter[str] = Counter()
    last = RunReport()
    schedule = Schedule()
    rungs = decide.ladder(loaded).looks
    for k in range(1, rungs + 1):
        part, kept = decide.rung_matrix(loaded, code, k, decided_at)
        last = chosen.run(part, st, code, options)
        ran.update(last.ran)
        if last.schedule is not None:
            schedule = schedule.then(last.schedule)
        if last.failed:
            break
        found = hooks.decide(matrix, store, decide.ask(loaded, k))
        decide.write_log(st, loaded.spec.name, k, found)
        decided_at = {d["name"]: d["look"] for d in found if d["decided"]}
        if level >= 0:
            hooks.console.print(decide.look_text(k, rungs, kept, found), highlight=False)
        if len(decided_at) == len(found):
            break
    # what the last rung found done covers the rungs before it
    return RunReport(
        ran=ran, skipped=last.skipped, failed=last.failed, blocked=last.blocked, schedule=schedule
    )


def _power(
    hooks: Hooks, o: Opened, matrix: Path, store: str | None, target: float, a: list[str],
    b: list[str], filters: list[str], pilot: str | None, effect: float | None,
    success: float | None, alpha: float, sims: int, seed: int,
) -> None:  # fmt: skip
    """`plan --power`: checks the options, prices the comparison's jobs, hands the rest to
    the results room."""
    from orchestrator.power import PowerAsk, comparison_cost, conditions

    if bool(a) != bool(b) or (not a and o.loaded.spec.decide is None):
        raise typer.BadParameter("--power: name the comparison with --a KEY=VALUE --b KEY=VALUE "
                                 "(or declare comparisons in a decide: block)")  # fmt: skip
    if (effect is None) != (success is None):
        raise typer.BadParameter("--effect and --success go together (a - b at b's success)")
    if effect is not None and pilot is not None:
        raise typer.BadParameter("--pilot or --effect/--success, not both")
    if sims < 100:
        raise typer.BadParameter(f"--sims: at least 100, got {sims}")
    narrow = conditions("--filter", filters)
    if a:
        asked = [("", conditions("--a", a), conditions("--b", b), narrow)]
    else:  # every comparison the decide: block declares (a per-task one, per task)
        from orchestrator import decide

        def text(d: dict[str, Any]) -> dict[str, str]:
            return {k: str(v) for k, v in d.items()}

        asked = [(c.name, text(c.a), text(c.b), {**narrow, **text(c.where)})
                 for c in decide.comparisons(o.loaded)]  # fmt: skip
    if hooks.power is None:
        raise typer.BadParameter("--power needs the results room (run it through `intact`)")
    tasks = sorted({str(s.axes["task"]) for s in o.graph.evals})
    for name, cond_a, cond_b, where in asked:
        if name:
            hooks.console.print(f"\n[bold]{name}[/]", highlight=False)
        cost = comparison_cost(o, cond_a, cond_b, where)
        hooks.power(matrix, store, PowerAsk(
            cond_a, cond_b, where, target, alpha, pilot, effect, success, sims, seed, tasks,
            (cost.train_seeds, cost.eval_seeds, cost.episodes), cost.core_h,
        ))  # fmt: skip


def choose_executor(
    loaded: LoadedMatrix, executor: str | None, local: bool, address: str | None
) -> Executor:
    """The executor a run uses: the matrix's `executor:` block (checked against the
    executors' registry, a `MatrixError` at its line), or the one a command line names
    (`--executor NAME`, `--local` for `serial`), with `--address` over its address."""
    from orchestrator.executors import matrix_executor
    from orchestrator.matrix.spec import MatrixError

    if local and executor not in (None, "serial"):
        raise typer.BadParameter(f"--local runs the serial executor, not --executor {executor}")
    try:
        return matrix_executor(loaded, "serial" if local else executor, {"address": address})
    except MatrixError:
        raise  # the matrix's own block, at its line
    except ValueError as exc:
        option = "--address" if address and "address" in str(exc) else "--executor"
        raise typer.BadParameter(f"{option}: {exc}") from None


def _tracker(loaded: LoadedMatrix, store: Store, log: Any) -> Tracker:
    """The MLflow tracker of a run, as the matrix's `tracking:` block sets it."""
    from orchestrator.tracking import Tracker

    t = loaded.spec.tracking
    return Tracker(store.root, loaded.spec.name, uri=t.uri, log=log, enabled=t.enabled)


def verbosity(quiet: bool, verbose: bool) -> int:
    """-1 for `-q`, 1 for `-v`, 0 for neither; both at once is a usage error."""
    if quiet and verbose:
        raise typer.BadParameter("--quiet and --verbose: one or the other")
    return -1 if quiet else 1 if verbose else 0


@contextmanager
def own_logging(level: int) -> Iterator[None]:
    """intact's own loggers at ERROR (`-q`) or DEBUG to stderr (`-v`) while a command runs,
    and back as they were after it (a test's next command starts from the same state)."""
    if level == 0:
        yield
        return
    loggers = [logging.getLogger(name) for name in OWN_LOGGERS]
    before = [lg.level for lg in loggers]
    if level > 0:
        logging.basicConfig(format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    for lg in loggers:
        lg.setLevel(logging.DEBUG if level > 0 else logging.ERROR)
    try:
        yield
    finally:
        for lg, was in zip(loggers, before, strict=True):
            lg.setLevel(was)


def progress_for(console: Console, level: int, bars: bool) -> RunProgress:
    """A run's progress at a verbosity: nothing when quiet; with `-v` the line per stage,
    finished job and finished cell that a pipe or a log gets (`RunProgress` prints lines
    where its console is not a terminal), in place of the bars; else bars when `bars`."""
    from orchestrator.monitor import RunProgress

    if level > 0:
        lines = Console(file=console.file, width=console.width, soft_wrap=True,
                        force_terminal=False)  # fmt: skip
        return RunProgress(lines, enabled=True)
    return RunProgress(console, enabled=bars and level == 0)


def _silent(_: str) -> None:
    """A log that keeps its messages to itself (`-q`)."""


def search(
    ctx: typer.Context,
    matrix: MatrixArg,
    store: StoreOpt = None,
    address: AddressOpt = None,
    local: LocalOpt = False,
    executor: ExecutorOpt = None,
    status: Annotated[bool, typer.Option(help="Show the study's trials; run nothing.")] = False,
    confirm: Annotated[
        bool, typer.Option(help="Run the confirmation matrix the search writes.")
    ] = True,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Search the matrix's `search:` space with Optuna (the study in the store's
    search/ folder; a re-run resumes it), write the best configurations and the default
    as a confirmation matrix on the test pairs under fresh training seeds, run it and
    print the paired tests, Holm-adjusted across the candidates."""
    from orchestrator.matrix.load import load_matrix
    from orchestrator.matrix.spec import MatrixError
    from orchestrator.search import journal_path, open_study, run_search
    from orchestrator.store import Store
    from orchestrator.store.objstore import is_local

    hooks = Hooks.of(ctx)
    level = verbosity(quiet, verbose)
    loaded = load_matrix(matrix)
    spec = loaded.spec
    if spec.search is None:
        raise MatrixError(str(matrix), None, "search", "this matrix declares no search",
                          "a search: block (README, Searching)")  # fmt: skip
    chosen = choose_executor(loaded, executor, local, address)
    st = Store(store or spec.store_path, create=not status)
    if not is_local(str(st.root)):
        raise MatrixError(str(matrix), None, "store", "a search keeps its study in a local "
                          "store", "a directory")  # fmt: skip
    journal = journal_path(st, spec.name)
    if status:
        _search_status(hooks.console, open_study(loaded, st, create=False), spec.search.trials,
                       journal)  # fmt: skip
        return
    prog = progress_for(hooks.console, level, bars=False)
    t0 = time.perf_counter()
    with own_logging(level):
        rep = run_search(loaded, st, _code(), chosen, progress=prog,
                         log=hooks.console.print if level >= 0 else _silent,
                         tracker=lambda ld: _tracker(ld, st, hooks.console.print))  # fmt: skip
    if level >= 0:
        hooks.console.print(
            f"search: {rep.trials} trials scored, {rep.pruned} pruned, {rep.failed} failed "
            f"this call; jobs run {dict(rep.ran)} in {time.perf_counter() - t0:.1f} s"
        )
    _search_status(hooks.console, open_study(loaded, st), spec.search.trials, journal)
    if confirm:
        with own_logging(level):
            _confirm(hooks, loaded, st, chosen, prog, rep.confirm, level)


def _confirm(
    hooks: Hooks, loaded: LoadedMatrix, st: Store, chosen: Executor, prog: RunProgress,
    written: Path | None, level: int,
) -> None:  # fmt: skip
    """Runs a search's confirmation matrix and prints its paired tests."""
    from orchestrator.executors.base import RunOptions
    from orchestrator.matrix.load import load_matrix
    from orchestrator.search import candidates, confirmation_path

    search = loaded.spec.search
    assert search is not None
    path = written or confirmation_path(st, loaded.spec.name)
    if not path.exists():
        hooks.console.print("no trial finished: nothing to confirm")
        raise typer.Exit(1)
    if level >= 0:
        hooks.console.print(f"confirmation matrix: {path}")
    t1 = time.perf_counter()
    conf = load_matrix(path)
    tracker = _tracker(conf, st, hooks.console.print)
    report = chosen.run(conf, st, _code(), RunOptions(progress=prog, tracker=tracker))
    if level >= 0:
        hooks.console.print(
            f"confirmation: ran {dict(report.ran)}, already done {dict(report.skipped)}, "
            f"failed {len(report.failed)} in {time.perf_counter() - t1:.1f} s"
        )
    if hooks.after_confirm is not None:
        hooks.after_confirm(path, None, candidates(path), search.objective.planner)
    if report.failed:
        raise typer.Exit(1)


def run(
    ctx: typer.Context,
    matrix: MatrixArg,
    store: StoreOpt = None,
    address: AddressOpt = None,
    local: LocalOpt = False,
    executor: ExecutorOpt = None,
    progress: Annotated[bool, typer.Option(help="Progress bars per stage with an ETA.")] = True,
    wait_for_store: Annotated[
        float,
        typer.Option(help="Seconds to wait for another run to release the store."),
    ] = 0.0,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Run what the store does not hold yet: on the matrix's executor (Ray, a local one on
    127.0.0.1 unless an address is given), or serially in-process with --local. Interrupt
    at any time: what finished is kept and a re-run resumes."""
    from orchestrator.executors.base import NodeLost, RunOptions
    from orchestrator.matrix.load import load_matrix
    from orchestrator.store import Store

    hooks = Hooks.of(ctx)
    console = hooks.console
    level = verbosity(quiet, verbose)
    loaded = load_matrix(matrix)
    chosen = choose_executor(loaded, executor, local, address)
    st = Store(store or loaded.spec.store_path)
    prog = progress_for(console, level, bars=progress)
    tracker = _tracker(loaded, st, prog.log)
    if level > 0:
        console.print(
            f"matrix {loaded.spec.name!r} ({matrix}), store {st.root}, executor {chosen.name}",
            highlight=False,
        )
        note = bf16_on_cpu_note(loaded)
        if note:
            console.print(note, highlight=False, markup=False)
    t0 = time.perf_counter()
    st.clean_temporaries()
    st.clean_folded()  # what a compaction stopped before its deletions left
    try:
        with own_logging(level), prog.running():
            logger.debug("code identity per job kind: %s", getattr(_code(), "kinds", {}))
            options = RunOptions(progress=prog, tracker=tracker, lock_wait_s=wait_for_store)
            if loaded.spec.decide is not None:
                rep = _run_decided(hooks, matrix, store, loaded, chosen, st, options, level)
            else:
                rep = chosen.run(loaded, st, _code(), options)
    except KeyboardInterrupt:
        console.print(
            "[yellow]interrupted[/]: finished jobs are in the store; run the same command "
            "again to resume"
        )
        raise typer.Exit(130) from None
    except NodeLost as exc:  # the executor gave up on its nodes
        console.print(f"[red]stopped[/]: {exc}", highlight=False)
        raise typer.Exit(1) from None
    if level >= 0:
        console.print(
            f"ran {dict(rep.ran)}, already done {dict(rep.skipped)}, failed {len(rep.failed)}"
            f"{f', blocked {rep.blocked}' if rep.blocked else ''} "
            f"in {time.perf_counter() - t0:.1f} s"
        )
        if rep.schedule is not None and rep.schedule.seconds:
            console.print(rep.schedule.summary(), highlight=False)
    if hooks.after_run is not None:
        hooks.after_run(matrix, store)
    if rep.failed:
        console.print(f"failures are listed by `intact status {matrix}`")
        raise typer.Exit(1)


def bf16_on_cpu_note(loaded: LoadedMatrix) -> str | None:
    """A line for a matrix whose cells train under bf16 autocast without a GPU in the portable
    mode: its oneDNN pin (AVX2) has no bf16 instructions, so each bf16 matmul is emulated,
    at many times the seconds of fp32 (docs/benchmarks.md measures it)."""
    from intact.numerics import mode

    if mode() != "portable":
        return None
    presets = sorted(
        {
            m.preset.name
            for m in loaded.blocks
            if m.train.precision == "bf16" and m.spec.train.resources.gpus == 0
        }
    )
    if not presets:
        return None
    return (
        f"note: the {', '.join(presets)} cells train under bf16 autocast on CPUs, which the "
        "portable AVX2 kernels emulate (a paper-multitask step took 13x its fp32 seconds "
        "here: docs/benchmarks.md); give them GPUs (train.resources.gpus), train in fp32 "
        "(train.overrides: {precision: fp32}), or run with INTACT_NUMERICS=native on a CPU "
        "with bf16"
    )


def plan(
    ctx: typer.Context,
    matrix: MatrixArg,
    store: StoreOpt = None,
    explain: Annotated[
        str | None,
        typer.Option(help="Where jobs come from: a job id (prefix) or KEY=VALUE[,...]."),
    ] = None,
    power: Annotated[
        float | None,
        typer.Option(
            help="Plan the design that gives the paired test of --a against --b this power "
            "(e.g. 0.8): training seeds x evaluation seeds x episodes and their core-hours."
        ),
    ] = None,
    a: Annotated[list[str], typer.Option("--a", help="--power: condition a, KEY=VALUE.")] = [],  # noqa: B006
    b: Annotated[list[str], typer.Option("--b", help="--power: condition b, KEY=VALUE.")] = [],  # noqa: B006
    filter: Annotated[
        list[str], typer.Option("--filter", "-f", help="--power: narrow both, KEY=VALUE.")
    ] = [],  # noqa: B006
    pilot: Annotated[
        str | None,
        typer.Option(
            help="--power: the records to take the effect from (a store, a file, a "
            "matrix; default: this matrix's records so far)."
        ),
    ] = None,  # fmt: skip
    effect: Annotated[
        float | None, typer.Option(help="--power: a stated effect, a - b in points.")
    ] = None,
    success: Annotated[
        float | None, typer.Option(help="--power with --effect: b's success rate in percent.")
    ] = None,
    alpha: Annotated[float, typer.Option(help="--power: the test's level.")] = 0.05,
    sims: Annotated[int, typer.Option(help="--power: simulated matrices per design.")] = 2000,
    seed: Annotated[int, typer.Option(help="--power: the simulations' seed.")] = 0,
) -> None:
    """Validate a matrix and show the jobs it expands to per kind: done, failed, to run.
    With --power P --a K=V --b K=V: the cheapest design whose paired test reaches power P."""
    hooks = Hooks.of(ctx)
    console = hooks.console
    o = open_matrix(matrix, store)
    if power is not None:
        _power(hooks, o, matrix, store, power, a, b, filter, pilot, effect, success, alpha,
               sims, seed)  # fmt: skip
        return
    if explain is not None:
        from orchestrator.matrix.explain import explain as why

        typer.echo(why(o.loaded, o.graph, o.store, o.code, explain), nl=False)
        return
    state = _state(o)
    title = f"{matrix}: matrix {o.loaded.spec.name!r}, store {o.store.root}"
    hours = estimates(o, state)
    console.print(_kinds_table(title, state, hours))
    known = [h for h in hours.values() if h is not None]
    gpus = any(j.resources.gpus > 0 for j in (*o.graph.datasets, *o.graph.trains))
    console.print(
        f"estimated {sum(known):.2f} core-hours to run"
        f"{'' if len(known) == len(hours) else ' (plus the kinds not measured)'}; "
        f"{'GPU-hours: not measured on this machine' if gpus else 'no GPU requested'} "
        "(per-unit costs measured on a 2-core CPU: intact/costs.py)",
        highlight=False,
    )
    note = bf16_on_cpu_note(o.loaded)
    if note:
        console.print(note, highlight=False, markup=False)
    console.print(_data_table(o.loaded.blocks))
    if o.loaded.spec.tables:
        console.print("feeds: " + "; ".join(o.loaded.spec.tables), highlight=False)
    if state.waiting:
        console.print(
            f"{state.waiting} {'jobs' if o.graph.slots else 'evaluations'} wait for "
            "checkpoints that training will write",
            highlight=False,
        )


def status(ctx: typer.Context, matrix: MatrixArg, store: StoreOpt = None) -> None:
    """Where a matrix stands, from the store: jobs per kind, each training cell's
    progress, and every failure with its error (the traceback is in the store's
    ledger)."""
    console = Hooks.of(ctx).console
    o = open_matrix(matrix, store)
    state = _state(o)
    title = f"matrix {o.loaded.spec.name!r}, store {o.store.root}"
    console.print(_kinds_table(title, state, estimates(o, state)))
    cells = Table(title="training cells", title_justify="left")
    for col in ("cell", "epochs", "step", "state"):
        cells.add_column(col)
    for c in state.cells:
        step = f"{c.step}/{c.total_steps}" if c.step is not None else "-"
        started = "started" if c.step is not None else "not started"
        cells.add_row(c.name, f"{c.epochs_done}/{c.epochs}", step, "done" if c.done else started)
    console.print(cells)
    if o.loaded.spec.decide is not None:
        from orchestrator import decide

        log = decide.read_log(o.store, o.loaded.spec.name)
        rungs = decide.ladder(o.loaded).looks
        if log is None:
            console.print(f"decide: no look yet ({rungs} rungs)", highlight=False)
        else:
            text = decide.look_text(log["looks"], rungs, len(o.graph.evals), log["decisions"])
            console.print(text.replace("in the rungs so far", "in the matrix"), highlight=False)
    _failures(console, o, state)


def _failures(console: Console, o: Opened, state: MatrixState) -> None:
    """Every failure with its error, and every damaged file the store met."""
    for f in state.failures:
        console.print(
            f"[red]failed[/] {f.job_id} ({f.attempts} attempt(s)): {f.error}", highlight=False
        )
    if state.failures:
        console.print(f"tracebacks: {o.store.root}/ledger/<job-id>.json", highlight=False)
    for path, why in sorted(o.store.damaged.items()):
        console.print(
            f"[red]damaged[/] {path}: {why} (not counted; the next run moves it aside "
            "and recomputes it)",
            highlight=False,
        )
    aside = o.store.set_aside()
    if aside:
        console.print(
            f"{len(aside)} damaged files were moved aside by earlier runs: {o.store.root}/damaged/",
            highlight=False,
        )


def audit(
    ctx: typer.Context,
    matrix: MatrixArg,
    store: StoreOpt = None,
    sample: Annotated[int, typer.Option(help="Jobs to rerun per kind.")] = 2,
    seed: Annotated[int, typer.Option(help="Seed of the draw of the sample.")] = 0,
    kinds: Annotated[
        str, typer.Option(help="Kinds to rerun, comma-separated: dataset,train,evaluate.")
    ] = "dataset,train,evaluate",
) -> None:
    """Rerun a seeded sample of the finished jobs on this machine and compare them with the
    store: dataset file hashes, checkpoint bytes (tensors where bytes differ), evaluation
    records, and outcome flips at smaller episode batchings per planner. Writes
    <store>/audit/audit-<UTC>.json; exit 0 when all matched with no flip, 1 otherwise."""
    from orchestrator import audit as auditing

    console = Hooks.of(ctx).console
    wanted = [k.strip() for k in kinds.split(",") if k.strip()]
    unknown = sorted(set(wanted) - set(auditing.KINDS))
    if unknown or not wanted:
        raise typer.BadParameter(
            f"--kinds: unknown kind(s) {', '.join(unknown) or '(none given)'}; "
            f"allowed: {','.join(auditing.KINDS)}"
        )
    if sample < 1:
        raise typer.BadParameter(f"--sample: at least 1 job per kind, got {sample}")
    o = open_matrix(matrix, store)
    chosen = auditing.sample_jobs(auditing.done_jobs(o), wanted, sample, seed)
    if chosen.size() == 0:
        raise typer.BadParameter(
            f"nothing to audit: store {o.store.root} holds no finished {'/'.join(wanted)} "
            f"job of matrix {o.loaded.spec.name!r} (run it first: intact run {matrix})"
        )
    report = auditing.run_audit(
        o, chosen, sample_size=sample, seed=seed, kinds=wanted,
        log=lambda text: console.print(text, highlight=False),
    )  # fmt: skip
    _audit_tables(console, report)
    path = auditing.write_audit(report, auditing.audit_dir(o.store, o.loaded.spec.name))
    note = auditing.report_dir_note(o.store)
    if note:
        console.print(note, highlight=False)
    verdict = "every rerun matched, no flip" if report.ok else "[red]differences found[/]"
    console.print(f"audit: {verdict}; wrote {path}", highlight=False)
    if not report.ok:
        raise typer.Exit(1)


def _audit_tables(console: Console, report: Any) -> None:
    """One table per kind (job, what was compared, equal, what differed), the flips per
    planner and batching, and the columns left out."""
    from orchestrator.audit import ENVIRONMENT_COLUMNS

    m = report.machine
    console.print(
        f"machine: {m['cpu']}, torch {m['torch']} ({m['cpu_capability']}), {m['threads']} threads",
        highlight=False,
    )
    for kind in ("dataset", "train", "evaluate"):
        found = [f for f in report.findings if f.kind == kind]
        if not found:
            continue
        table = Table(title=f"audit: {kind}", title_justify="left")
        for col in ("job", "cell", "compared", "equal", "what differed"):
            table.add_column(col)
        for f in found:
            what = "; ".join(f.differences + f.notes) or "-"
            table.add_row(f.job_id, f.name, f.compared, "yes" if f.equal else "[red]no[/]", what)
        console.print(table)
    if report.flips:
        table = Table(title="outcome flips against the stored records", title_justify="left")
        for col in ("planner", "batch", "stored batch", "jobs", "episodes", "flips",
                    "flip rate", "episodes differing"):  # fmt: skip
            table.add_column(col, justify="left" if col == "planner" else "right")
        for c in report.flips:
            counts = (c.batch, c.stored_batch, c.jobs, c.episodes, c.flips)
            table.add_row(c.planner, *map(str, counts), f"{c.rate:.3f}", str(c.differing))
        console.print(table)
    reasons: dict[str, list[str]] = {}
    for column, why in sorted(report.excluded.items()):
        reasons.setdefault(why, []).append(column)
    if reasons:
        left = "; ".join(f"{', '.join(cols)} ({why})" for why, cols in reasons.items())
        console.print(f"not compared: {left}", highlight=False)
    if any(f.kind == "evaluate" for f in report.findings):
        env = ", ".join(ENVIRONMENT_COLUMNS)
        console.print(f"compared, a difference noted but not counted: {env}", highlight=False)


def schema() -> None:
    """Print the matrix file's JSON Schema (for editors' YAML language server)."""
    from orchestrator.matrix.schema import schema_text

    typer.echo(schema_text(), nl=False)


def register(app: typer.Typer, hooks: Hooks) -> None:
    """Adds run, plan, status, search, audit and schema to `app`, each given `hooks` as its
    `ctx.obj`."""
    settings = {"obj": hooks}
    for command in (search, run, plan, status, audit, schema):
        app.command(command.__name__, context_settings=settings)(command)


def _search_status(console: Console, study: Any, budget: int, journal: Path) -> None:
    """The study's trials: state, value and values, best first."""
    from orchestrator.search import params_text

    if study is None:
        console.print(f"no study yet ({journal} does not exist)")
        return
    table = Table(title=f"study {study.study_name}: {len(study.trials)} of {budget} trials "
                  f"({journal}; optuna-dashboard reads it)")  # fmt: skip
    for col in ("trial", "state", "value", "params"):
        table.add_column(col)
    maximize = study.direction.name == "MAXIMIZE"
    rows = sorted(study.trials, key=lambda t: (t.value is None,
                  -(t.value or 0) if maximize else (t.value or 0), t.number))  # fmt: skip
    for t in rows:
        value = "" if t.value is None else f"{t.value:.4f}"
        table.add_row(str(t.number), t.state.name.lower(), value, params_text(t.params))
    console.print(table)
