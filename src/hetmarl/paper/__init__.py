"""The paper's experiments: one function per figure (``figures``), the report writer (``report``),
the scales as data (``scales``, ``scales/*.yaml``) and the paper's own facts (``settings``).

Imports run one way: report -> figures -> context -> scales, settings.

The names are imported when first asked for: ``figures`` and ``scales`` need torch and the
simulator, and the command line builds its parser from ``settings`` alone, so that
``hetmarl --help`` does not wait for them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from hetmarl.paper.figures import FIGURES
    from hetmarl.paper.report import reproduce
    from hetmarl.paper.scales import SCALES, Scale, load_scale

__all__ = ["FIGURES", "SCALES", "Scale", "load_scale", "reproduce"]


def __getattr__(name: str) -> Any:
    if name == "FIGURES":
        from hetmarl.paper.figures import FIGURES

        return FIGURES
    if name == "reproduce":
        from hetmarl.paper.report import reproduce

        return reproduce
    if name in ("SCALES", "Scale", "load_scale"):
        from hetmarl.paper import scales

        return getattr(scales, name)
    raise AttributeError(f"module 'hetmarl.paper' has no attribute {name!r}")
