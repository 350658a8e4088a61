"""Headless rollout videos of a trained run (GIF or MP4)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import torch

from hetmarl.checkpoint import atomic_write_bytes
from hetmarl.envs import TeamEnv
from hetmarl.errors import HetmarlError
from hetmarl.evaluate import EVAL_SEED, load_run, policy_for
from hetmarl.ppo import distributions as D

FORMATS = (".gif", ".mp4")
# H.264 players want frame sizes in 16-pixel macro blocks; imageio would otherwise rescale the
# frames and print a warning on every render.
MACRO_BLOCK = 16


def render(
    run_dir: str | Path,
    out: str | Path,
    checkpoint: str = "last",
    obs_noise: float = 0.0,
    deterministic: bool = True,
    steps: int | None = None,
    seed: int = EVAL_SEED,
    fps: int = 20,
) -> Path:
    out = Path(out)
    if out.suffix.lower() not in FORMATS:
        raise HetmarlError(f"--out {str(out)!r}: the video must end in {' or '.join(FORMATS)}")
    cfg, state, _ = load_run(run_dir, checkpoint)
    env = TeamEnv(dataclasses.replace(cfg.env, obs_noise=obs_noise), num_envs=1, seed=seed)
    model = policy_for(cfg, state, env)
    generator = torch.Generator().manual_seed(seed)
    env.seed(seed)
    obs = env.reset()
    frames = [env.render()]
    with torch.no_grad():
        for _ in range(steps or cfg.env.episode_steps):
            mean, log_std, _ = model(obs)
            action = mean if deterministic else D.sample(mean, log_std, generator)
            obs, *_ = env.step(D.executed(model, action))
            frames.append(env.render())
    _write_video(out, frames, fps)
    return out


def _write_video(out: Path, frames, fps: int) -> None:
    import imageio.v3 as iio

    suffix = out.suffix.lower()
    if suffix == ".gif":
        data = iio.imwrite("<bytes>", frames, extension=".gif", duration=1000 / fps, loop=0)
    else:
        try:
            # FFMPEG (the imageio-ffmpeg dependency, which bundles the binary), not whatever else imageio finds.
            data = iio.imwrite("<bytes>", [_pad_to_blocks(f) for f in frames], extension=".mp4", plugin="FFMPEG", fps=fps)
        except Exception as err:
            why = str(err) or type(err).__name__
            raise HetmarlError(f"cannot write mp4 ({why}); pip install imageio-ffmpeg or write a .gif") from None
    atomic_write_bytes(out, lambda f: f.write(data))


def _pad_to_blocks(frame, block: int = MACRO_BLOCK):
    """Pad a frame's height and width (edge pixels) to multiples of the codec's block size."""
    h, w = frame.shape[:2]
    pad = ((0, -h % block), (0, -w % block)) + ((0, 0),) * (frame.ndim - 2)
    return np.pad(frame, pad, mode="edge")
