"""The README's configuration table, generated from ``config.py``: one row per key, its default
(the fast preset's / the paper preset's where they differ) and its docstring.

``python -m hetmarl.config_table README.md`` rewrites the table between the README's two
``config-table`` markers; ``tests/test_config_table.py`` checks that it is current.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import re
import sys
from pathlib import Path
from typing import Any

from hetmarl import config as config_module
from hetmarl.config import Config
from hetmarl.presets import PRESETS

START, END = "<!-- config-table:start -->", "<!-- config-table:end -->"


def field_docstrings(cls: type) -> dict[str, str]:
    """``{field: docstring}`` of a dataclass, read from the string that follows each field in its source."""
    tree = ast.parse(inspect.getsource(cls))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs = {}
    for node, after in zip(body, body[1:]):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            if isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant) and isinstance(after.value.value, str):
                docs[node.target.id] = after.value.value
    return docs


def _value(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return f"{v:,}".replace(",", " ")
    return str(v)


def _cell(text: str) -> str:
    """A docstring as one Markdown table cell: one line, single backticks, pipes escaped."""
    text = re.sub(r"\s+", " ", text).strip().replace("``", "`")
    return text.replace("|", "\\|")


def config_table() -> str:
    """The table, as Markdown lines."""
    rows = ["| key | default | meaning |", "|---|---|---|"]
    defaults = Config()
    for section in dataclasses.fields(Config):
        if section.name == "preset":
            continue
        part = getattr(defaults, section.name)
        docs = field_docstrings(getattr(config_module, type(part).__name__))
        for f in dataclasses.fields(part):
            key = f"{section.name}.{f.name}"
            base = getattr(part, f.name)
            fast, paper = (PRESETS[p].get(key, base) for p in ("fast", "paper"))
            default = _value(base) if fast == paper == base else f"{_value(fast)} / {_value(paper)}"
            rows.append(f"| `{key}` | {default} | {_cell(docs.get(f.name, ''))} |")
    return "\n".join(rows)


def with_table(readme: str) -> str:
    """``readme`` with the text between the markers replaced by the current table."""
    before, start, rest = readme.partition(START)
    _, end, after = rest.partition(END)
    if not start or not end:
        raise ValueError(f"the README has no {START} ... {END} block")
    return f"{before}{START}\n{config_table()}\n{END}{after}"


if __name__ == "__main__":
    path = Path(sys.argv[1] if len(sys.argv) > 1 else "README.md")
    path.write_text(with_table(path.read_text()))
