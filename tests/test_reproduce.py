"""Every ``hetmarl reproduce NAME --scale smoke`` end to end: real (tiny) runs, figures, a report."""

import re

import pytest

from hetmarl.cli import main
from hetmarl.reproduce import FIGURES, reproduce


@pytest.mark.parametrize("name", list(FIGURES))
def test_reproduce_smoke(name, tmp_path):
    report = reproduce(name, "smoke", out=tmp_path, workers=2)
    text = report.read_text()
    assert text.startswith("# ") and "`smoke` scale" in text
    assert "| claim | paper | measured | reproduced? | criterion |" in text
    rows = [line for line in text.splitlines() if line.startswith("| ") and "n/a (smoke)" in line]
    assert rows, "no claim rows"
    for image in re.findall(r"\]\(([^)]+\.png)\)", text):
        assert (report.parent / image).stat().st_size > 5000, image
    assert "Wall time" in text and "Machine" in text and "hetmarl reproduce" in text
    runs = list((tmp_path / "smoke" / "runs").glob("*/*/config.yaml"))
    assert len(runs) >= 2


def test_reproduce_bad_input(capsys, tmp_path):
    assert main(["reproduce", "fig9", "--out", str(tmp_path)]) == 2
    assert main(["reproduce", "fig3-vector-field", "--scale", "huge", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "fig9" in err[0] and "huge" in err[1]
