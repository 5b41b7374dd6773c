"""`intact`: the composition root. It adds each room's commands to one application and owns
the one error path; it holds no logic of its own.

- `data` (science only) comes from `intact.commands`;
- `run`, `plan`, `status`, `search`, `audit` come from `orchestrator.commands`, `store
  compact` and `store gc` from `orchestrator.store_commands`, `submit` from
  `orchestrator.submit`;
- `results ...` comes from `results.commands`, reading matrices through the orchestrator's
  store (the analysis room never imports the orchestrator).

Every user error (a bad option, a malformed matrix, unreadable records) reaches `RootGroup`
as an exception and leaves as lines on stderr with exit code 2; a bug still shows its
traceback.

Start-up is kept short (`intact --help` answers at once): the command modules import
pydantic, Arrow, DuckDB, torch, Ray, MLflow and Optuna inside the commands that need them,
and `tests/test_cli.py` holds that budget. `NO_COLOR` (set and not empty) turns off every
colour and style of the console and of the help."""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from typing import Annotated, Any, Literal

# The portable kernels (intact.numerics), set before anything can import torch: every job
# this process or its local Ray workers run computes the same bytes on AVX2 and AVX-512.
from intact import numerics

numerics.pin_portable()

import typer  # noqa: E402
from rich.console import Console  # noqa: E402

from intact import commands as science  # noqa: E402
from orchestrator import commands as matrices  # noqa: E402
from orchestrator import store_commands, submit  # noqa: E402
from results import commands as analysis  # noqa: E402

# The errors a user can fix, as (module, class): each carries a message naming the file,
# line, key or option. Their modules load pydantic, Arrow and DuckDB, so they are looked up
# when an error is met (`user_errors`), not imported at start-up.
USER_ERRORS: tuple[tuple[str, str], ...] = (
    ("orchestrator.matrix.spec", "MatrixError"),
    ("results.errors", "ResultsError"),
    ("orchestrator.store.layout", "StoreError"),
)


def user_errors() -> tuple[type[Exception], ...]:
    """The user-error classes whose modules are imported: one that is not cannot have been
    raised, and looking it up must not import it (a malformed matrix would then wait for
    DuckDB)."""
    found: list[type[Exception]] = [typer.TyperException]
    for module, name in USER_ERRORS:
        if module in sys.modules:
            found.append(getattr(sys.modules[module], name))
    return tuple(found)


def no_color() -> bool:
    """Whether the environment asks for no colour: `NO_COLOR` set and not empty
    (https://no-color.org)."""
    return os.environ.get("NO_COLOR", "") != ""


def _plain_help() -> None:
    """Typer's help without colour or style. Rich alone keeps bold and dim under
    `NO_COLOR`; no colour system writes no escape code at all."""
    from typer import rich_utils

    rich_utils.COLOR_SYSTEM = None


def _user_error(exc: Exception) -> str:
    """The lines for a user error: our own messages as written, the parser's (an unknown
    option, a missing argument) after the command they belong to."""
    if not isinstance(exc, typer.TyperException):
        return str(exc)
    ours = isinstance(exc, typer.BadParameter) and exc.param is None and not exc.param_hint
    text = exc.message if ours else exc.format_message()
    ctx = getattr(exc, "ctx", None)
    if not text.strip():
        return ""  # typer prints the help of a bare `intact` itself
    return f"{ctx.command_path}: {text}" if ctx is not None and not ours else text


class RootGroup(typer.core.TyperGroup):
    """Runs a command and maps its user errors to stderr and exit code 2."""

    def main(
        self,
        args: Sequence[str] | None = None,
        prog_name: str | None = None,  # always `intact`, so messages name the real command
        complete_var: str | None = None,
        standalone_mode: bool = True,
        **extra: Any,
    ) -> Any:
        if no_color():
            _plain_help()
            extra.setdefault("color", False)  # click's echo strips its ANSI codes too
        try:
            rv = super().main(args, "intact", complete_var, standalone_mode=False, **extra)
            code = rv if isinstance(rv, int) else 0
        except typer.Abort:
            code = 1
        except Exception as exc:
            if not isinstance(exc, user_errors()):
                raise
            text = _user_error(exc)
            if text:
                typer.echo(text, err=True)
            code = 2
        if standalone_mode:
            sys.exit(code)
        return code


app = typer.Typer(
    cls=RootGroup,
    add_completion=True,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
    help="INTACT world-model experiments, reproducibly, from a laptop to a cluster.",
    epilog="Shell completion: `intact --install-completion` from your shell (then open a new "
    "one), or `intact --show-completion` for the script itself. NO_COLOR=1: no colours.",
)


def _console() -> Console:
    """A terminal gets rich output at its width; a pipe or a log gets long lines unwrapped
    (rich would hard-wrap them at 80 columns). `NO_COLOR` leaves out every style (rich alone
    would keep bold)."""
    color: Literal["auto"] | None = None if no_color() else "auto"
    if sys.stdout.isatty():
        return Console(soft_wrap=True, color_system=color)
    width = int(os.environ.get("COLUMNS") or 160)
    return Console(width=width, soft_wrap=True, color_system=color)


def _version(value: bool) -> None:
    if value:
        from importlib import metadata

        from intact.provenance import code_version, science_identity

        try:
            pkg = metadata.version("intact-matrix")
        except metadata.PackageNotFoundError:
            pkg = "unknown"
        typer.echo(f"intact-matrix {pkg} (code {code_version()}, science {science_identity()})")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option("--version", callback=_version, is_eager=True, help="Print the version."),
    ] = False,
) -> None:
    """INTACT world-model experiments, reproducibly, from a laptop to a cluster."""


console = _console()
_matrix_source = matrices.StoreMatrices()
science.register(app, console)
matrices.register(
    app,
    matrices.Hooks(
        console,
        after_run=lambda matrix, store: analysis.matrix_table(_matrix_source, matrix, store),
        after_confirm=lambda matrix, store, names, planner: analysis.confirm_table(
            _matrix_source, matrix, store, names, planner
        ),
        power=lambda matrix, store, ask: analysis.power_table(_matrix_source, matrix, store, ask),
        decide=lambda matrix, store, ask: analysis.decide_looks(_matrix_source, matrix, store, ask),
    ),
)
app.add_typer(analysis.build(_matrix_source), name="results")
app.add_typer(store_commands.build(console), name="store")
submit.register(app, console)


def main(argv: Sequence[str] | None = None) -> int:
    """The console script's entry point; returns the exit code."""
    return int(app(args=argv, standalone_mode=False) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
