"""The README's configuration table is the one ``hetmarl.config_table`` generates from config.py."""

import dataclasses
from pathlib import Path

from hetmarl.config import Config
from hetmarl.config_table import END, START, config_table, field_docstrings, with_table

README = Path(__file__).resolve().parents[1] / "README.md"


def test_the_readme_table_is_current():
    text = README.read_text()
    assert with_table(text) == text, "regenerate it: python -m hetmarl.config_table README.md"
    assert text.count(START) == 1 and text.count(END) == 1


def test_every_key_has_a_row_and_a_docstring():
    table = config_table()
    for section in dataclasses.fields(Config):
        if section.name == "preset":
            continue
        cls = type(getattr(Config(), section.name))
        docs = field_docstrings(cls)
        for f in dataclasses.fields(cls):
            assert docs.get(f.name), f"{section.name}.{f.name} has no docstring"
            assert f"| `{section.name}.{f.name}` |" in table


def test_a_default_the_presets_change_shows_both():
    rows = {line.split("|")[1].strip(): line.split("|")[2].strip() for line in config_table().splitlines()[2:]}
    assert rows["`ppo.lr`"] == "0.001 / 5e-05" and rows["`model.hidden`"] == "128" and rows["`ppo.clip`"] == "0.2"
