"""Watching a run: ``gridnav animate RUN_DIR [--method M] [--experiment I] [--out path.gif]``.

The greedy episode of one trained policy is replayed through the Gymnasium env with
``render_mode="rgb_array"``, and its frames are the GIF's frames, pixel for pixel: the robot,
its trail, the cells its eight range sensors report (framed in blue, local observation) and a
ring on every blocked move (a collision). The GIF keeps the frames' exact colours (a palette of
the colours they use; the pictures have a handful).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gridnav import runfolder

FPS = 4
CELL_PIXELS = 24


def replay_world(world):
    """The world a trained policy is replayed in: the study's own, less what only shapes the
    rewards of training and that the Gymnasium adapter cannot carry (the turn cost's warm-up;
    the belief potential, whose map memory the adapter's state lacks). The policy never sees a
    reward, so its moves and the frames are the same."""
    import dataclasses

    potential = "manhattan" if world.potential == "belief" else world.potential
    return dataclasses.replace(world, turn_warmup=0, potential=potential)


def episode_frames(run, method: str, experiment: int = 0, cell_pixels: int = CELL_PIXELS):
    """``(frames, cells, collisions)`` of the greedy episode of ``method``'s policy in
    ``experiment`` of ``run`` (a :class:`gridnav.experiments.policies.Run`)."""
    from gridnav.world.gym_env import GridNavGymEnv

    policy = run.policy(method, experiment)
    env = GridNavGymEnv(
        run.grid_map,
        run.config.observation,
        world=replay_world(run.config.world),
        render_mode="rgb_array",
        cell_pixels=cell_pixels,
    )
    obs, _ = env.reset(seed=0)
    frames, cells, collisions = [env.render()], [run.grid_map.start], 0
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(policy.act(obs))
        frames.append(env.render())
        cells.append(info["position"])
        collisions += int(info["collided"])
        done = terminated or truncated
    return frames, cells, collisions


def gif_bytes(frames, fps: int = FPS) -> bytes:
    """An endlessly looping GIF of ``frames`` (uint8[H, W, 3]), colours kept exactly."""
    import io

    from PIL import Image

    stack = np.stack(frames).astype(np.uint32)
    packed = (stack[..., 0] << 16) | (stack[..., 1] << 8) | stack[..., 2]  # one int per pixel
    colours, index = np.unique(packed, return_inverse=True)
    if len(colours) > 256:
        raise ValueError(f"frames: {len(colours)} colours, a GIF holds at most 256")
    index = index.reshape(packed.shape).astype(np.uint8)
    rgb = np.stack([(colours >> 16) & 255, (colours >> 8) & 255, colours & 255], axis=1)
    palette = rgb.astype(np.uint8).reshape(-1).tolist()
    images = []
    for plane in index:
        image = Image.fromarray(plane, mode="L").convert("P")
        image.putpalette(palette)
        images.append(image)
    buf = io.BytesIO()
    duration = [1000 // fps] * len(images)
    duration[-1] = 1500  # rest on the last frame before the loop starts again
    images[0].save(
        buf,
        format="GIF",
        save_all=True,
        append_images=images[1:],
        duration=duration,
        loop=0,
        optimize=False,
        disposal=1,
    )
    return buf.getvalue()


def read_gif(path) -> list[np.ndarray]:
    """The frames of a GIF as uint8[H, W, 3] arrays (what a viewer shows)."""
    from PIL import Image, ImageSequence

    with Image.open(path) as image:
        return [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(image)]


def animate(
    run_dir,
    method: str | None = None,
    experiment: int = 0,
    out=None,
    fps: int = FPS,
    cell_pixels: int = CELL_PIXELS,
) -> Path:
    """Write the GIF of a greedy episode; returns its path (default
    ``RUN_DIR/animations/<method>-<experiment>.gif``)."""
    from gridnav.experiments.policies import Run
    from gridnav.validation import positive_int

    positive_int("fps", fps, 60)
    positive_int("cell_pixels", cell_pixels, 64)
    run = Run(run_dir)
    if method is None:
        if not run.methods:
            raise ValueError(f"method: {run.path} saved no policy to animate")
        method = run.methods[0]
    frames, _, _ = episode_frames(run, method, experiment, cell_pixels)
    data = gif_bytes(frames, fps)
    if out is None:
        target = run.path / "animations" / f"{method}-{experiment}.gif"
        target.parent.mkdir(exist_ok=True)
    else:
        target = Path(out)
        if target.suffix.lower() != ".gif":
            raise ValueError(f"out: got {str(out)!r}, allowed a path ending in .gif")
        if not target.parent.is_dir():
            raise ValueError(f"out: {target.parent} is not a folder")
    return runfolder.atomic_write(target, lambda f: f.write(data))


def animate_learners(run_dir) -> list[Path]:
    """``animations/<learner>-0.gif`` for every learner of ``run_dir`` that saved a policy (the
    report embeds them); a folder without policies (or none at all) gives none."""
    from gridnav.experiments.policies import Run

    try:
        run = Run(run_dir)
    except ValueError:
        return []
    return [animate(run.path, m, 0) for m in run.methods]
