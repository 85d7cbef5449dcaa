"""User-facing errors: each carries one line naming the file, the field and the fix.

The CLIs catch :class:`UserError` and print its message without a traceback.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml


class UserError(Exception):
    """A problem with the user's input; its message is complete and shown as is."""


class SpecError(UserError):
    """A sensor spec or scene recipe that does not validate."""


def load_yaml_file(path: str | Path) -> Any:
    """Parse a YAML file; :class:`SpecError` naming the file (and line) if unreadable or not YAML."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SpecError(f"{path}: file not found") from None
    except IsADirectoryError:
        raise SpecError(f"{path}: is a directory, expected a YAML file") from None
    except UnicodeDecodeError:
        raise SpecError(f"{path}: not a text file (expected YAML)") from None
    except OSError as err:
        raise SpecError(f"{path}: cannot read ({err.strerror})") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(err, "problem", None) or "invalid YAML"
        raise SpecError(f"{path}:{where}: YAML syntax error: {problem}") from None
