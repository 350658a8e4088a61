"""The paper's experiments: one function per figure (``figures``), the report writer (``report``),
the scales as data (``scales``, ``scales/*.yaml``) and the paper's own facts (``settings``).

Imports run one way: report -> figures -> context -> scales, settings.
"""

from hetmarl.paper.figures import FIGURES
from hetmarl.paper.report import reproduce
from hetmarl.paper.scales import SCALES, Scale, load_scale

__all__ = ["FIGURES", "SCALES", "Scale", "load_scale", "reproduce"]
