"""Same seed, same metrics (on CPU); different seed, different metrics."""

from conftest import tiny_config
from hetmarl.logger import read_metrics
from hetmarl.training import train
from test_checkpoint import comparable


def test_same_seed_same_metrics(tmp_path):
    a = train(tiny_config(model="gppo"), out=tmp_path / "a", tensorboard=False)
    b = train(tiny_config(model="gppo"), out=tmp_path / "b", tensorboard=False)
    c = train(tiny_config(model="gppo", extra=["train.seed=1"]), out=tmp_path / "c", tensorboard=False)
    rows = [comparable(read_metrics(r.run_dir / "metrics.csv")) for r in (a, b, c)]
    assert rows[0] == rows[1]
    assert rows[0] != rows[2]
