"""The command line's app, its one-line errors and the checks shared by the verbs (:mod:`sctqp.cli`)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Annotated, Any, NoReturn

import typer
from typer.core import TyperGroup

try:  # typer >= 0.2x vendors click
    from typer._click.exceptions import ClickException, NoArgsIsHelpError, UsageError
except ImportError:  # pragma: no cover - older typer on top of click
    from click.exceptions import ClickException, NoArgsIsHelpError, UsageError

import sctqp
from sctqp.errors import SctqpError

MIN_DURATION_S = 0.1
"""Shortest closed-loop run of ``sctqp demo`` (s): 100 control ticks at 1 kHz."""
MAX_DURATION_S = 600.0
"""Longest closed-loop run of ``sctqp demo`` (s); the rollout logs take about 0.2 kB per tick."""
MAX_SEED = 2**63 - 1
"""Largest random seed accepted."""
FIGURE_SUFFIXES = (".png", ".pdf", ".svg")
"""Figure formats ``sctqp learn --out`` writes (chosen by the suffix, case-insensitive)."""


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _fail(message: str) -> NoReturn:
    """Print ``error: message`` as one line on stderr and exit with code 2."""
    typer.echo(f"error: {_one_line(message)}", err=True)
    raise typer.Exit(code=2)


def _usage_message(error: ClickException) -> str:
    message = error.format_message()
    context = getattr(error, "ctx", None)
    if isinstance(error, UsageError) and context is not None:
        message = f"{_one_line(message)} (see '{context.command_path} --help')"
    return message


class _OneLineErrors(TyperGroup):
    """The command group: usage errors, SctqpError and OSError become one line on stderr and exit code 2."""

    def make_context(self, info_name: str | None, args: list[str], parent: Any = None, **extra: Any) -> Any:
        try:
            return super().make_context(info_name, args, parent=parent, **extra)
        except NoArgsIsHelpError:
            raise
        except ClickException as error:
            _fail(_usage_message(error))

    def invoke(self, ctx: Any) -> Any:
        try:
            return super().invoke(ctx)
        except NoArgsIsHelpError:
            raise
        except ClickException as error:
            _fail(_usage_message(error))
        except BrokenPipeError:
            raise
        except (SctqpError, OSError) as error:
            _fail(str(error))


app = typer.Typer(
    cls=_OneLineErrors,
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_show_locals=False,
    help="Shared control skills for assistive robot arms.",
)


def _show_version(value: bool) -> None:
    if value:
        typer.echo(f"sctqp {sctqp.__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: Annotated[
        bool,
        typer.Option("--version", is_eager=True, callback=_show_version, help="print the version and exit"),
    ] = False,
) -> None:
    """Shared control skills for assistive robot arms."""


# --- argument checks (before any long work) -----------------------------------------------------------------


def _bad(option: str, message: str) -> NoReturn:
    raise typer.BadParameter(message, param_hint=f"'{option}'")


def _check_seed(seed: int) -> None:
    if not 0 <= seed <= MAX_SEED:
        _bad("--seed", f"{seed} is not allowed; give an integer from 0 to {MAX_SEED}")


def _nearest_existing(path: Path) -> Path:
    """The path itself or its closest existing ancestor."""
    current = path.absolute()
    while not current.exists() and current != current.parent:
        current = current.parent
    return current


def _check_can_write_in(option: str, folder: Path, target: Path) -> None:
    """``folder`` (the closest existing ancestor of ``target``) must be a folder we can create files in."""
    if not folder.is_dir():
        _bad(option, f"{target} cannot be created: {folder} is a file, not a folder")
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as error:
        _bad(option, f"{target} cannot be written: no permission to write in {folder} ({error.strerror})")


def _check_output_folder(option: str, folder: Path, files: list[str]) -> None:
    """``folder`` is (or can be made) a writable folder, and none of ``files`` in it is a directory."""
    if folder.exists() and not folder.is_dir():
        _bad(option, f"{folder} is a file; give a folder (the command writes several files into it)")
    _check_can_write_in(option, _nearest_existing(folder), folder)
    for name in files:
        if (folder / name).is_dir():
            _bad(option, f"{folder / name} is a directory; the command needs to write a file there")


def _check_output_file(option: str, path: Path, suffixes: tuple[str, ...]) -> None:
    """``path`` is a file path with one of ``suffixes`` (any case) that can be written (parents created)."""
    if path.is_dir():
        _bad(option, f"{path} is a directory; give a file name such as {path / ('skill' + suffixes[0])}")
    if path.suffix.lower() not in suffixes:
        _bad(option, f"{path} must end with {', '.join(suffixes)} (the suffix chooses the format)")
    if path.exists() and not os.access(path, os.W_OK):
        _bad(option, f"{path} exists and cannot be overwritten (no write permission)")
    _check_can_write_in(option, _nearest_existing(path.parent), path)


def _kernel_cache_is_cold() -> bool:
    """True when no numba cache index exists (the first run compiles the kernels, about 5 s)."""
    places = [Path(sctqp.__file__).parent, Path.home() / ".cache" / "numba"]
    if os.environ.get("NUMBA_CACHE_DIR"):
        places.append(Path(os.environ["NUMBA_CACHE_DIR"]))
    for place in places:
        try:
            if place.is_dir() and next(place.rglob("*.nbi"), None) is not None:
                return False
        except OSError:
            continue
    return True


def _announce_compilation() -> None:
    if _kernel_cache_is_cold():
        typer.echo("compiling kernels on first run (about 5 s; cached for the next runs)...")


SKILL_SUFFIX = ".npz"
"""Suffix of skill files (``sctqp learn --out``)."""
TEMPLATE_SUFFIX = ".toml"
"""Suffix of template files."""
RECORD_SKILLS = ("approach", "descend", "lift")
"""The pick skills ``sctqp record`` can demonstrate."""
MAX_RECORDED_DEMOS = 100
"""Most demonstrations ``sctqp record`` records in one run."""
INPUT_DEVICES = ("keyboard", "gamepad", "none")
"""Input devices of ``sctqp teleop`` (and ``script:FILE``, a key script)."""
