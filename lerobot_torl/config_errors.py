"""One error type for every bad value of a lerobot_torl config, so the CLI user reads which flag is wrong.

Why not ``ValueError``: draccus builds each config by calling the dataclass, and turns a ``ValueError`` or
``TypeError`` raised by ``__post_init__`` into ``ParsingError("Couldn't instantiate class X using the given
arguments.")``, dropping the message (``draccus.parsers.decoding.decode_dataclass``). It re-raises its own
``ParsingError``/``DecodingError`` untouched, and LeRobot's CLI parser (``lerobot.configs.parser.wrap``) prints
a ``DecodingError`` as one ``error: ...`` line and exits 1 instead of showing a traceback. So a config check
that raises ``ConfigError`` reaches the user of ``lerobot-train``/``lerobot-eval``/``lerobot-record`` and of our own
draccus CLIs (``parse_or_exit``) as its message, with the flag and the allowed values. Draccus only, no lerobot:
the lerobot-free configs (tactile pads) raise it too.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path
from typing import Sequence, TypeVar

from draccus.utils import DecodingError

T = TypeVar("T")


class ConfigError(DecodingError):
    """A config field with a value outside its range or choices; the message names the flag (``--policy.fusion``)."""

    def __init__(self, message: str):
        super().__init__((), message)


def check_choice(flag: str, value, choices: Sequence) -> None:
    if value not in choices:
        raise ConfigError(f"{flag}={value!r} is not one of {list(choices)}")


def check_range(
    flag: str,
    value,
    low=None,
    high=None,
    low_open: bool = False,
    high_open: bool = False,
    allow_none: bool = False,
) -> None:
    """``value`` within [low, high] (``*_open``: excluding that end); ``None`` passes only with ``allow_none``."""
    if value is None and allow_none:
        return
    ok = value is not None and not (isinstance(value, float) and value != value)  # NaN is never in range
    if ok and low is not None:
        ok = value > low if low_open else value >= low
    if ok and high is not None:
        ok = value < high if high_open else value <= high
    if not ok:
        left = "(" if low_open else "["
        right = ")" if high_open else "]"
        span = f"{left}{'-inf' if low is None else low}, {'inf' if high is None else high}{right}"
        raise ConfigError(f"{flag} must be in {span}, got {value!r}")


def check_dir(flag: str, value: str | None) -> None:
    """``value`` (when given) is an existing local directory."""
    if value is not None and not Path(value).expanduser().is_dir():
        raise ConfigError(f"{flag}={value!r}: no such directory ({Path(value).expanduser().resolve()})")


_REPO_ID = re.compile(r"^[A-Za-z0-9][\w.-]*(/[A-Za-z0-9][\w.-]*)?$")


def check_dir_or_repo(flag: str, value: str | None) -> None:
    """``value`` is an existing local directory or reads as a Hub repo id (``owner/name``).

    Local-looking values are checked first: ``/abs``, ``./rel``, ``~/x``, ``a/b/c``, and ``a/b`` whose ``a`` is a local
    directory (``outputs/ref``) must exist, so a typo in a path says so instead of failing later as a bad repo id.
    """
    if value is None:
        return
    path = Path(value).expanduser()
    if path.is_dir():
        return
    if path.exists():
        raise ConfigError(
            f"{flag}={value!r} is a file; expected a checkpoint directory or a Hub repo id (owner/name)"
        )
    first = value.split("/", 1)[0]
    if _REPO_ID.match(value) and "/" in value and not Path(first).is_dir():
        return
    raise ConfigError(
        f"{flag}={value!r}: no such directory ({path.resolve()}); give an existing checkpoint directory "
        "(e.g. .../checkpoints/last/pretrained_model) or a Hub repo id (owner/name)"
    )


def parse_or_exit(config_class: type[T], args: Sequence[str] | None = None, prog: str | None = None) -> T:
    """``draccus.parse`` that prints a bad flag as one ``error:`` line and exits 2 (what LeRobot's CLIs do, exit 1)."""
    import draccus

    try:
        return draccus.parse(config_class=config_class, args=args, prog=prog)
    except DecodingError as exc:
        print(f"{prog or 'error'}: error: {root_config_error(exc) or exc}", file=sys.stderr)
        raise SystemExit(2) from None


def parse_command_or_exit(
    config_class: type[T], commands: Sequence[str], args: Sequence[str] | None = None, prog: str = ""
) -> tuple[str, T]:
    """``<prog> <command> --flag=value ...``: the first argument picks the command, the flags after it are one draccus
    config (``parse_or_exit``). ``-h``/``--help`` alone prints the commands; a missing or unknown command is one
    ``error:`` line and exit 2."""
    args = list(sys.argv[1:] if args is None else args)
    usage = f"usage: {prog} {{{','.join(commands)}}} [--flag=value ...]   ({prog} <command> --help lists the flags)"
    if args[:1] in (["-h"], ["--help"]):
        print(usage)
        raise SystemExit(0)
    if not args or args[0] not in commands:
        print(f"{prog}: error: {usage}", file=sys.stderr)
        raise SystemExit(2)
    return args[0], parse_or_exit(config_class, args=args[1:], prog=f"{prog} {args[0]}")


def root_config_error(exc: BaseException) -> ConfigError | None:
    """The ConfigError under draccus' "Could not decode the value into any of the given types" wrapper of an
    optional field (``env: X | None``), so our own CLIs print only the line that names the flag."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, ConfigError):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None
