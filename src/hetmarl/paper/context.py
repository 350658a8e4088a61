"""What a figure of ``hetmarl reproduce`` works with: the scale, where its runs live, and what it
adds to the report (figures, claims, notes, training milestones)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from hetmarl.analysis.verdicts import Verdict
from hetmarl.errors import HetmarlError
from hetmarl.paper.scales import Scale
from hetmarl.sweeps import load_sweep, run_sweep


@dataclass
class Claim:
    claim: str
    paper: str
    measured: str
    verdict: Verdict
    """As judged from the numbers; the report shows "n/a" at a scale that is not judged (smoke)."""
    judged: bool = True
    scale: str = ""
    """The scale's name, shown as the reason when the claim is not judged."""

    @property
    def label(self) -> str:
        return self.verdict.label if self.judged else self.verdict.not_judged(self.scale).label


@dataclass
class Context:
    name: str
    scale: Scale
    out: Path
    workers: int | None
    ray: str | None
    figures: list[tuple[str, str]] = field(default_factory=list)
    claims: list[Claim] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    progress: list[str] = field(default_factory=list)
    """Milestones in frames and gradient steps beside the paper's (added by the figures)."""
    run_dirs: list[Path] = field(default_factory=list)
    trained: dict[str, list[Path]] = field(default_factory=dict)
    """Run dirs per scenario, for the settings and progress sections."""

    @property
    def judged(self) -> bool:
        return self.scale.judged

    def train(self, scenario: str, models: list[str], extra_grid: dict | None = None) -> list[Path]:
        """Train models x seeds (x extra grid) on a scenario through the sweep engine; run dirs."""
        overrides = self.scale.overrides(scenario)
        grid = {"model.name": models, **(extra_grid or {})}
        tag = "-".join([scenario, *(k.split(".")[-1] for k in (extra_grid or {}))])
        spec = load_sweep(
            {
                "name": tag,
                "scenario": scenario,
                "preset": self.scale.preset,
                "set": overrides,
                "grid": grid,
                "seeds": self.scale.plan(scenario).seeds,
            }
        )
        # Runs live beside the figures, shared by every figure of this scale (fig5 reuses fig3/fig4).
        sweep_dir = self.out.parent / "runs" / tag
        outcomes = run_sweep(spec, out_dir=sweep_dir, workers=self.workers, ray=self.ray)
        failed = [o for o in outcomes if o.status == "failed"]
        if failed:
            raise HetmarlError(f"{len(failed)} training run(s) failed, e.g. {failed[0].run_dir}: {failed[0].error}")
        # Relative to where the command runs, so reports and CSVs name no machine-specific paths.
        dirs = [Path(os.path.relpath(o.run_dir)) for o in outcomes]
        self.run_dirs += [d for d in dirs if d not in self.run_dirs]
        known = self.trained.setdefault(scenario, [])
        known += [d for d in dirs if d not in known]
        return dirs

    def claim(self, claim: str, paper: str, measured: str, verdict: Verdict) -> None:
        self.claims.append(Claim(claim, paper, measured, verdict, self.judged, self.scale.name))
