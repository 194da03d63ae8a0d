"""Offscreen MuJoCo rendering of a bundle's team at fixed preferences: one labelled panel per omega,
side by side, written as an animated GIF (Pillow). Headless: MuJoCo's EGL backend unless MUJOCO_GL says otherwise."""
from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported: no display on servers

from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from moma_ac.core import testbed  # noqa: E402
from moma_ac.deploy.bundle import load_team, team_policy  # noqa: E402
from moma_ac.util.errors import MomaError  # noqa: E402
from moma_ac.core.evaluation import EVAL_SEED  # noqa: E402
from moma_ac.util.io import atomic_write_bytes  # noqa: E402


def bundle_policy(bundle: str | Path):
    """(manifest, team policy) of a bundle, loaded once for all the panels."""
    agents = load_team(bundle)
    return agents[0].manifest, team_policy(agents)


def rollout_frames(task_id: str, policy, omega, steps: int, width: int = 320, height: int = 240,
                   seed: int = EVAL_SEED) -> tuple[list[np.ndarray], np.ndarray]:
    """Deterministic episode of a team policy at `omega` (the first evaluation seed), one RGB frame
    per control step from a camera tracking the torso. Returns (frames, per-step vector rewards [T, d])."""
    import mujoco

    env = testbed.make(task_id)
    model, data = env.gym_env.unwrapped.model, env.gym_env.unwrapped.data
    try:
        renderer = mujoco.Renderer(model, height, width)
    except Exception as e:  # no GL context: say which backend failed, once
        raise MomaError(f"offscreen rendering failed with MUJOCO_GL={os.environ.get('MUJOCO_GL')}: {e}") from e
    camera = mujoco.MjvCamera()
    camera.type, camera.trackbodyid = mujoco.mjtCamera.mjCAMERA_TRACKING, 1
    camera.distance, camera.elevation, camera.azimuth = 3.5, -15.0, 90.0
    w = np.asarray(omega, dtype=np.float32).reshape(1, -1)
    obs = env.reset_arrays(seed=seed).astype(np.float32)
    frames, rewards = [], []
    try:
        for _ in range(steps):
            renderer.update_scene(data, camera)
            frames.append(renderer.render().copy())
            obs, r, term, trunc = env.step_arrays(policy(obs[None], w)[0])
            obs = obs.astype(np.float32)
            rewards.append(r)
            if term or trunc:
                break
    finally:
        renderer.close()
        env.close()
    return frames, np.asarray(rewards)


def side_by_side_gif(panels: list[tuple[str, list[np.ndarray], np.ndarray]], objectives: tuple[str, ...],
                     out: str | Path, fps: int = 20) -> Path:
    """panels: (title, frames, rewards) per omega. Each frame is labelled with the title and the running
    vector return; shorter episodes hold their last frame. Written atomically."""
    import io

    from PIL import Image, ImageDraw

    n = max(len(f) for _, f, _ in panels)
    images = []
    for t in range(n):
        tiles = []
        for title, frames, rewards in panels:
            k = min(t, len(frames) - 1)
            tile = Image.fromarray(frames[k])
            ret = rewards[:k].sum(0) if k else np.zeros(len(objectives))
            draw = ImageDraw.Draw(tile)
            draw.text((6, 4), title, fill=(255, 255, 255))
            draw.text((6, 18), "  ".join(f"{o} {v:.0f}" for o, v in zip(objectives, ret)), fill=(255, 255, 255))
            tiles.append(tile)
        sheet = Image.new("RGB", (sum(t.width for t in tiles), tiles[0].height))
        x = 0
        for tile in tiles:
            sheet.paste(tile, (x, 0))
            x += tile.width
        images.append(sheet.quantize(colors=128))
    buf = io.BytesIO()
    images[0].save(buf, format="GIF", save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    out = Path(out)
    atomic_write_bytes(out, buf.getvalue())
    return out
