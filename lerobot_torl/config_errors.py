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
from typing import Any, Callable, Sequence, TypeVar

from draccus.utils import DecodingError, ParsingError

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


def check_multiple(flag: str, value: int | None, of: int, of_flag: str) -> None:
    """``value`` (when given) is a positive multiple of ``of`` (the value of ``of_flag``)."""
    if value is not None and (value < of or value % of):
        raise ConfigError(f"{flag}={value} must be a positive multiple of {of_flag}={of}")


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
    """``draccus.parse`` that prints a bad flag as one ``error:`` line and exits 2 (what LeRobot's CLIs do, exit 1).

    ``--config_path=<file.yaml>`` (draccus' own argument) reads settings in the config's layout from a YAML file,
    flags given beside it win; a missing file, a YAML syntax error or a key the config lacks is one ``error:``
    line too."""
    import draccus
    import yaml

    args = list(sys.argv[1:] if args is None else args)
    config_file = _config_path_arg(args)
    try:
        if config_file is not None and not Path(config_file).is_file():
            raise ConfigError(f"--config_path={config_file!r}: no such file")
        return draccus.parse(config_class=config_class, args=args, prog=prog)
    except DecodingError as exc:
        # draccus' own messages (a key the config lacks, under an optional choice field) span lines: one line here
        message = root_config_error(exc) or " ".join(str(exc).split())
        print(f"{prog or 'error'}: error: {message}", file=sys.stderr)
        raise SystemExit(2) from None
    except ParsingError as exc:
        # draccus' "Failed to load config from <stream>" around the YAML parser's error: say which file and why
        if config_file is None or not isinstance(exc.__cause__, yaml.YAMLError):
            raise
        reason = " ".join(str(exc.__cause__).split())
        print(f"{prog or 'error'}: error: --config_path={config_file}: {reason}", file=sys.stderr)
        raise SystemExit(2) from None


def _config_path_arg(args: Sequence[str]) -> str | None:
    """The value of ``--config_path=X`` / ``--config_path X`` in ``args`` (the last one wins, as in argparse)."""
    found = None
    for i, arg in enumerate(args):
        if arg.startswith("--config_path="):
            found = arg.split("=", 1)[1]
        elif arg == "--config_path" and i + 1 < len(args):
            found = args[i + 1]
    return found


def parse_command_or_exit(
    config_class: type[T], commands: Sequence[str], args: Sequence[str] | None = None, prog: str = ""
) -> tuple[str, T]:
    """``<prog> <command> --flag=value ...``: the first argument picks the command, the flags after it are one draccus
    config (``parse_or_exit``). ``-h``/``--help`` alone prints the commands; a missing or unknown command is one
    ``error:`` line and exit 2."""
    return parse_subcommand_or_exit(dict.fromkeys(commands, config_class), args=args, prog=prog)


def parse_subcommand_or_exit(
    configs: dict[str, type | tuple[type, Callable]],
    args: Sequence[str] | None = None,
    prog: str = "",
    description: str | None = None,
) -> tuple[str, Any]:
    """``parse_command_or_exit`` with one draccus config class per command: ``configs`` maps each command (in the
    order the usage lists them) to the config its flags build, or to a (config, runner) pair as a CLI's command
    table holds them (the runner is the caller's to call). ``<prog> -h``/``--help`` prints the usage line
    (then ``description``, when given); ``<prog> <command> --help`` lists that command's flags; a missing or unknown
    command is one ``error:`` line and exit 2, and so is a bad flag (``parse_or_exit``). Returns (command, cfg)."""
    args = list(sys.argv[1:] if args is None else args)
    commands = list(configs)
    usage = f"usage: {prog} {{{','.join(commands)}}} [--flag=value ...]   ({prog} <command> --help lists the flags)"
    if args[:1] in (["-h"], ["--help"]):
        print(usage)
        if description:
            print(f"\n{description.strip()}")
        raise SystemExit(0)
    if not args or args[0] not in configs:
        print(f"{prog}: error: {usage}", file=sys.stderr)
        raise SystemExit(2)
    config = configs[args[0]]
    config = config[0] if isinstance(config, tuple) else config
    return args[0], parse_or_exit(config, args=args[1:], prog=f"{prog} {args[0]}")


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
