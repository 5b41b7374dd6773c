"""Search, then confirm: Optuna as a matrix stage (`search:` in a matrix, `intact search`).

The driver owns the study: it asks Optuna for trials, turns each into one block of an
ordinary matrix (its objective options as a variant named by their hash, its training
overrides, its planner parameters; evaluated on the validation pairs), runs a batch of
`concurrency` trials through the executor, scores each by a query over its own records and
tells Optuna. The study lives in a journal file inside the store (`search/<name>.journal`,
written by the driver alone, readable by `optuna-dashboard`); trials are jobs of the graph,
so their ids are content ids: a restarted search re-runs nothing that finished, a trial
asked again after a crash resumes its jobs, and two trials with equal values share them.

With a pruner, every epoch of a trial is evaluated; on Ray, as a trial's epoch lands on
all its cells, its value is reported and a trial the pruner stops has its training killed.

At the end the best `confirm.top` trials and the default are written as a confirmation
matrix: named variants `candidate_<rank>` and `default`, fresh training seeds, the test
pairs (never the validation pairs the search selected on), ready for `intact run` and the
paired tests of the results room (`intact search` runs it unless told not to)."""

from __future__ import annotations

import hashlib
import json
import math
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

import intact.axes as axis_table
from orchestrator.executors.base import Executor, RunOptions
from orchestrator.matrix.load import load_matrix
from orchestrator.matrix.search_space import VARIANT, Dim, dims
from orchestrator.matrix.spec import LoadedMatrix, MatrixSpec, SearchSpec
from orchestrator.store import Store

if TYPE_CHECKING:
    from orchestrator.monitor import RunProgress
    from orchestrator.tracking import Tracker

SEARCH_DIR = "search"


# -- trials as matrix blocks ---------------------------------------------------------------------
def suggest(trial: Any, d: Dim) -> Any:
    s = d.spec
    if s.categorical is not None:
        return trial.suggest_categorical(d.name, list(s.categorical))
    if s.int_ is not None:
        step = int(s.step) if s.step else 1
        return trial.suggest_int(d.name, s.int_[0], s.int_[1], log=s.log, step=step)
    assert s.float_ is not None
    return trial.suggest_float(d.name, s.float_[0], s.float_[1], log=s.log, step=s.step)


def _hash(value: Any) -> str:
    return hashlib.sha256(json.dumps(value, sort_keys=True).encode()).hexdigest()[:10]


def block(data: dict[str, Any], spec: MatrixSpec, params: dict[str, Any], *, seeds: list[int],
          pairs: str, epochs: Any, name: str | None = None) -> dict[str, Any]:  # fmt: skip
    """One trial (or confirmation candidate) as a matrix block: the base matrix's training
    with the trial's overrides, its objective as a variant (named by the hash of its base and
    options unless `name` is given; the base objective itself where nothing varies), and the
    objective's planner setting with the trial's parameters, on `pairs`."""
    search = spec.search
    assert search is not None
    train = dict(data["train"])
    base = spec.train.axes.objective[0]
    base = params.get(VARIANT, base)
    variants = dict(spec.train.variants)
    options: dict[str, Any] = {}
    if base in variants:  # a named variant: its own base and options
        options = {k: v for k, v in variants[base].items() if k != "base"}
        base = str(variants[base]["base"])
    overrides = dict(spec.train.overrides)
    planner = dict(spec.eval.planners[search.objective.planner])
    for d in dims(search):
        if d.name not in params or d.target == "variant":
            continue
        if d.target == "objective":
            options[d.key] = params[d.name]
        elif d.target == "train":
            overrides[d.key] = params[d.name]
        else:
            planner[d.key] = params[d.name]
    objective = base
    if options or name:
        objective = name or f"s{_hash({'base': base, **options})}"
        variants = {objective: {"base": base, **options}}
    else:
        variants = {}
    seed, cell = axis_table.axis("seed").key, axis_table.axis("objective").key
    # the train split: the validation pairs a trial is scored on and the test pairs a
    # confirmation reports lie in episodes no trial or candidate trained on
    train.update(overrides=overrides, variants=variants, split="train",
                 axes={seed: list(seeds), cell: [objective]})  # fmt: skip
    train.pop("objective_overrides", None)
    ev = dict(data["eval"])
    ev.update({axis_table.axis("planner").key: {search.objective.planner: planner},
               axis_table.axis("pair_source").key: [pairs], axis_table.axis("epoch").key: epochs,
               axis_table.axis("protocol").key: [search.objective.protocol]})  # fmt: skip
    ev.pop("except", None)
    ev.pop("only", None)
    ev.pop("zip", None)
    return {"train": train, "eval": ev}


def matrix_file(data: dict[str, Any], blocks: list[dict[str, Any]], path: Path,
                store: str) -> Path:  # fmt: skip
    """A matrix of `blocks` under the base's shared keys (its own kinds and search left out)."""
    shared = {k: data[k] for k in ("name", "executor", "tracking", "tasks", "data") if k in data}
    doc = {**shared, "store": store, "blocks": blocks}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(yaml.safe_dump(doc, sort_keys=False))
    tmp.replace(path)
    return path


# -- scoring -------------------------------------------------------------------------------------
def trial_value(loaded: LoadedMatrix, store: Store, code: str, epoch: int | None) -> float | None:
    """The macro over tasks of each task's mean success on the batch matrix `loaded`'s own
    evaluations of its cells at `epoch` (None: each cell's last); None if any is missing."""
    from orchestrator.matrix.graph import expand_matrix

    graph = expand_matrix(loaded, code)
    ids: dict[str, str] = {}
    for slot in graph.evals:
        want = epoch if epoch is not None else graph.final_epochs.get(slot.train_id)
        if slot.epoch != want:
            continue
        ck = store.checkpoint(slot.train_id, slot.epoch)
        if ck is None:
            return None
        ids[slot.job(ck[1], code).id] = slot.axes["task"]
    done = store.done_evals()
    if not ids or not set(ids) <= done:
        return None
    rows = store.read_records(set(ids)).select(["job_id", "success"]).to_pylist()
    per_task: dict[str, list[float]] = defaultdict(list)
    for r in rows:
        per_task[ids[r["job_id"]]].append(float(r["success"]))
    return math.fsum(math.fsum(v) / len(v) for v in per_task.values()) / len(per_task)


@dataclass
class Pruning:
    """Reports each live trial's value per epoch as its evaluations land (Ray) and names the
    training jobs of a trial the pruner stops."""

    trials: dict[str, Any]  # train job id -> its optuna.Trial
    expected: dict[tuple[str, int], int]  # (train job id, epoch) -> evaluations
    got: dict[tuple[str, int], list[tuple[str, float, int]]] = field(
        default_factory=lambda: defaultdict(list)
    )
    pruned: set[int] = field(default_factory=set)
    reported: set[tuple[int, int]] = field(default_factory=set)

    def __call__(self, slot: Any, job: Any, result: dict[str, float]) -> list[str]:
        trial = self.trials.get(slot.train_id)
        if trial is None or trial.number in self.pruned:
            return []
        self.got[(slot.train_id, slot.epoch)].append(
            (slot.axes["task"], result["success"], int(result.get("episodes", 1)))
        )
        mine = [t for t, tr in self.trials.items() if tr.number == trial.number]
        keys = [(t, slot.epoch) for t in mine]
        if any(len(self.got[k]) < self.expected.get(k, 0) for k in keys):
            return []
        if (trial.number, slot.epoch) in self.reported:
            return []
        self.reported.add((trial.number, slot.epoch))
        per_task: dict[str, list[tuple[float, int]]] = defaultdict(list)
        for k in keys:
            for task, v, n in self.got[k]:
                per_task[task].append((v, n))
        value = math.fsum(_episode_mean(v) for v in per_task.values()) / len(per_task)
        trial.report(value, slot.epoch)
        if trial.should_prune():
            self.pruned.add(trial.number)
            return mine
        return []


def _episode_mean(jobs: list[tuple[float, int]]) -> float:
    """The success over the episodes of a task's evaluation jobs, from each job's (success,
    episodes): the plain mean of the jobs' means where they hold equally many episodes
    (every evaluation unsharded, or equal shards), else weighted by their episodes (an
    evaluation's shorter last shard)."""
    if len({n for _, n in jobs}) == 1:
        return math.fsum(v for v, _ in jobs) / len(jobs)
    return math.fsum(v * n for v, n in jobs) / sum(n for _, n in jobs)


# -- the study -----------------------------------------------------------------------------------
def journal_path(store: Store, name: str) -> Path:
    return Path(store.root, SEARCH_DIR, f"{name}.journal")


def open_study(loaded: LoadedMatrix, store: Store, *, create: bool = True) -> Any:
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    spec = loaded.spec
    search = spec.search
    assert search is not None
    path = journal_path(store, spec.name)
    if not create and not path.exists():
        return None
    path.parent.mkdir(parents=True, exist_ok=True)
    storage = JournalStorage(JournalFileBackend(str(path)))
    s = search.sampler
    sampler: Any
    if s.name == "grid":
        space = {d.name: d.values() for d in dims(search)}
        sampler = optuna.samplers.GridSampler(space, seed=s.seed)
    elif s.name == "random":
        sampler = optuna.samplers.RandomSampler(seed=s.seed)
    else:
        sampler = optuna.samplers.TPESampler(seed=s.seed)
    pruner: Any = optuna.pruners.NopPruner()
    p = search.pruner
    if p is not None and p.name == "median":
        pruner = optuna.pruners.MedianPruner(n_startup_trials=p.startup_trials,
                                             n_warmup_steps=p.warmup_epochs)  # fmt: skip
    elif p is not None:
        pruner = optuna.pruners.ThresholdPruner(lower=p.lower, upper=p.upper,
                                                n_warmup_steps=p.warmup_epochs)  # fmt: skip
    return optuna.create_study(
        study_name=spec.name, storage=storage, sampler=sampler, pruner=pruner,
        direction=search.objective.direction, load_if_exists=True,
    )  # fmt: skip


def _grid_left(search: SearchSpec, study: Any) -> int | None:
    """Grid points no trial holds yet (None for other samplers)."""
    if search.sampler.name != "grid":
        return None
    ds = dims(search)
    points = math.prod(len(d.values() or []) for d in ds)
    held = {tuple(t.params.get(d.name) for d in ds) for t in study.trials if t.params}
    return points - len(held)


def _tell(study: Any, number: int, **kw: Any) -> None:
    """`study.tell`, through the grid sampler's known error: telling the last grid point of an
    ask-and-tell study calls `Study.stop` outside `optimize` (the trial is recorded)."""
    try:
        study.tell(number, **kw)
    except RuntimeError as exc:
        if "Study.stop" not in str(exc):
            raise


@dataclass
class SearchReport:
    trials: int = 0  # finished this call
    pruned: int = 0
    failed: int = 0
    ran: dict[str, int] = field(default_factory=lambda: defaultdict(int))
    confirm: Path | None = None


def run_search(
    loaded: LoadedMatrix, store: Store, code: str, executor: Executor, *,
    log: Callable[[str], None] = print, progress: RunProgress | None = None,
    tracker: Callable[[LoadedMatrix], Tracker] | None = None,
) -> SearchReport:  # fmt: skip
    """Asks, runs and tells until the budget is spent (or the grid visited), then writes the
    confirmation matrix. A trial left running by a killed driver runs (from the store) and is
    told first. Each batch of trials runs on `executor` (with `progress`, and the tracker
    `tracker` makes for the batch's matrix); a pruner needs an executor that can watch a
    run (`can_watch`), and without one the trials run to the end, unpruned."""
    import optuna

    spec = loaded.spec
    search = spec.search
    assert search is not None
    from orchestrator.matrix.spec import document

    data = document(loaded.path)
    study = open_study(loaded, store)
    report = SearchReport()
    root = Path(store.root, SEARCH_DIR)
    epochs = "all" if search.pruner is not None else _objective_epochs(search)
    done_states = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED,
                   optuna.trial.TrialState.FAIL)  # fmt: skip
    prune = search.pruner is not None and executor.can_watch
    if search.pruner is not None and not prune:
        log(f"the {executor.name} executor cannot watch a run: trials run without pruning")
    while True:
        stale = [t for t in study.trials if t.state == optuna.trial.TrialState.RUNNING]
        finished = sum(t.state in done_states for t in study.trials)
        batch: list[tuple[int, dict[str, Any], Any]] = [(t.number, t.params, None) for t in stale]
        left = search.trials - finished - len(stale)
        grid = _grid_left(search, study)
        room = min(search.concurrency - len(batch), left, left if grid is None else grid)
        for _ in range(max(0, room)):
            trial = study.ask()
            params = {d.name: suggest(trial, d) for d in dims(search)}
            batch.append((trial.number, params, trial))
        if not batch:
            break
        blocks = [block(data, spec, p, seeds=list(spec.train.axes.seed), pairs="validation",
                        epochs=epochs) for _, p, _ in batch]  # fmt: skip
        first, last = batch[0][0], batch[-1][0]
        path = matrix_file(data, blocks, root / f"trials-{first}-{last}.yaml", str(store.root))
        batch_loaded = load_matrix(path)
        per_trial = [_one_block(batch_loaded, i) for i in range(len(batch))]
        watcher = _pruning(batch, per_trial, code) if prune else None
        log(f"trials {first}-{last}: " + "; ".join(params_text(p) for _, p, _ in batch))
        options = RunOptions(progress=progress, watcher=watcher,
                             tracker=tracker(batch_loaded) if tracker else None)  # fmt: skip
        rep = executor.run(batch_loaded, store, code, options)
        for k, v in rep.ran.items():
            report.ran[k] += v
        for (number, params, _), one in zip(batch, per_trial, strict=True):
            if watcher is not None and number in watcher.pruned:
                _tell(study, number, state=optuna.trial.TrialState.PRUNED)
                report.pruned += 1
                log(f"trial {number} pruned")
                continue
            value = trial_value(one, store, code, _objective_epochs_int(search))
            if value is None:
                _tell(study, number, state=optuna.trial.TrialState.FAIL)
                report.failed += 1
                log(f"trial {number} failed: its evaluations are not all in the store")
                continue
            _tell(study, number, values=value)
            report.trials += 1
            log(f"trial {number}: {value:.4f} ({params_text(params)})")
    report.confirm = write_confirmation(loaded, store, study)
    return report


def _objective_epochs(search: SearchSpec) -> Any:
    e = search.objective.epoch
    return "last" if e == "last" else [int(e)]


def _objective_epochs_int(search: SearchSpec) -> int | None:
    e = search.objective.epoch
    return None if e == "last" else int(e)


def _one_block(batch: LoadedMatrix, i: int) -> LoadedMatrix:
    """Block `i` of a batch matrix as a matrix of its own (its jobs only)."""
    from dataclasses import replace

    b = batch.blocks[i]
    return replace(batch, spec=b.spec, resolved=b, blocks=(b,),
                   block_lines=(batch.block_lines[i],),
                   block_origins=(batch.block_origins[i],))  # fmt: skip


def _pruning(batch: list[tuple[int, dict, Any]], per_trial: list[LoadedMatrix],
             code: str) -> Pruning | None:  # fmt: skip
    from orchestrator.matrix.graph import expand_matrix

    trials: dict[str, Any] = {}
    expected: dict[tuple[str, int], int] = defaultdict(int)
    for (_, _, trial), one in zip(batch, per_trial, strict=True):
        if trial is None:  # resumed after a crash: scored at the end, not pruned
            continue
        graph = expand_matrix(one, code)
        for tr in graph.trains:
            trials[tr.id] = trial
        for slot in graph.evals:
            expected[(slot.train_id, slot.epoch)] += 1
    return Pruning(trials, dict(expected)) if trials else None


def params_text(params: dict[str, Any]) -> str:
    return ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                     for k, v in params.items())  # fmt: skip


# -- confirm --------------------------------------------------------------------------------------
def best_trials(study: Any, top: int) -> list[Any]:
    import optuna

    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    reverse = study.direction == optuna.study.StudyDirection.MAXIMIZE
    done.sort(key=lambda t: (-t.value if reverse else t.value, t.number))
    return done[:top]


def confirmation_path(store: Store, name: str) -> Path:
    return Path(store.root, SEARCH_DIR, f"{name}-confirm.yaml")


def write_confirmation(loaded: LoadedMatrix, store: Store, study: Any) -> Path | None:
    """The best trials as `candidate_<rank>` and the matrix's own configuration as `default`,
    under the confirmation's fresh training seeds, on the test pairs, at the objective's
    epoch: one matrix for `intact run` and `intact results compare`."""
    from orchestrator.matrix.spec import document

    spec = loaded.spec
    search = spec.search
    assert search is not None
    best = best_trials(study, search.confirm.top)
    if not best:
        return None
    data = document(loaded.path)
    seeds = list(search.confirm.seeds)
    epochs = _objective_epochs(search)
    blocks = [block(data, spec, {}, seeds=seeds, pairs="test", epochs=epochs, name="default")]
    blocks += [block(data, spec, t.params, seeds=seeds, pairs="test", epochs=epochs,
                     name=f"candidate_{i}") for i, t in enumerate(best, 1)]  # fmt: skip
    doc_name = f"{spec.name}-confirm"
    path = confirmation_path(store, spec.name)
    data = {**data, "name": doc_name}
    header = "# Written by `intact search`: " + "; ".join(
        f"candidate_{i} = trial {t.number} ({params_text(t.params)}; validation {t.value:.4f})"
        for i, t in enumerate(best, 1)
    )
    matrix_file(data, blocks, path, str(store.root))  # the search's store: its datasets
    path.write_text(header + "\n" + path.read_text())
    return path


def candidates(path: Path) -> list[str]:
    """The candidate names of a confirmation matrix, best first."""
    text = yaml.safe_load(path.read_text())
    names = [b["train"]["axes"]["objective"][0] for b in text["blocks"]]
    return [n for n in names if n != "default"]
