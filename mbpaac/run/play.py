"""Watch a trained agent: `mbpaac play RUN_DIR [--episodes N] [--video out.mp4] [--greedy]`.

Rebuilds the env and network from the run's `policy.pt` (weights + config), plays N episodes
with the evaluation protocol (no-op starts, stochastic policy unless --greedy), prints each
raw return, and writes an MP4 of the game as a person sees it: the ALE's RGB screen, upscaled,
with episode, step and running score in a side strip. A second vector env with the same seed
and the same actions renders the RGB screen (the ALE is deterministic here: sticky actions
off), so the agent's 84x84 input and the video show the same game.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from mbpaac import config as C

SCALE = 3          # 210x160 -> 630x480
STRIP = 180        # px of the side strip
FPS = 15           # 60 Hz emulator / frame_skip 4


class PlayError(ValueError):
    """A run dir that cannot be played; one line saying why and what to do."""


def load_policy(run_dir: Path):
    """(net, cfg) from run_dir/policy.pt, or PlayError naming what is wrong."""
    import torch

    from mbpaac.registry import NETWORKS
    from mbpaac.run.train import POLICY

    run_dir = Path(run_dir)
    try:
        status = json.loads((run_dir / "run.json").read_text()).get("status")
    except (OSError, ValueError, AttributeError):
        raise PlayError(f"{run_dir}: not a run directory (no readable run.json)") from None
    path = run_dir / POLICY
    if status != "COMPLETED":
        raise PlayError(f"{run_dir}: run is {status}, not COMPLETED; finish it first "
                        f"(rerun it to resume)")
    if not path.exists():
        raise PlayError(f"{path}: missing (a run writes it with every checkpoint; "
                        "rerun the run to make one)")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=False)
        cfg = C.resolve({k: v for k, v in blob["config"].items() if k in C.SCHEMA})
        net = NETWORKS[cfg["network"]](blob["n_actions"], cfg["init"])
        net.load_state_dict(blob["net"])
    except Exception as e:  # truncated, zeroed, or another file
        raise PlayError(f"{path}: unreadable policy ({e.__class__.__name__}); rerun the run "
                        "to write it again") from None
    if blob.get("rom") != C.rom_id(cfg["game"]):
        raise PlayError(f"{path}: trained on ROM {blob.get('rom')!r}, but game "
                        f"{cfg['game']!r} is ROM {C.rom_id(cfg['game'])!r} here")
    net.eval()
    return net, cfg, blob


def _strip(height: int, lines: list[str]) -> np.ndarray:
    from PIL import Image, ImageDraw

    img = Image.new("RGB", (STRIP, height), (20, 20, 20))
    draw = ImageDraw.Draw(img)
    for i, text in enumerate(lines):
        draw.text((10, 12 + 22 * i), text, fill=(235, 235, 235))
    return np.asarray(img)


def filmstrip(shots: list[tuple[np.ndarray, int, float]], n: int = 8) -> np.ndarray:
    """(RGB screen (210, 160, 3), step, score) of one episode -> n evenly spaced screens side
    by side, each captioned with its step and running score: (210 + 24, n * 160, 3) uint8."""
    from PIL import Image, ImageDraw

    pick = np.linspace(0, len(shots) - 1, min(n, len(shots))).round().astype(int)
    tiles = []
    for i in pick:
        frame, step, score = shots[i]
        img = Image.new("RGB", (frame.shape[1], frame.shape[0] + 24), (20, 20, 20))
        img.paste(Image.fromarray(frame), (0, 0))
        ImageDraw.Draw(img).text((6, frame.shape[0] + 6), f"step {step}  score {score:g}",
                                 fill=(235, 235, 235))
        tiles.append(np.asarray(img))
    return np.concatenate(tiles, 1)


def play(run_dir: Path, episodes: int = 1, video: Path | None = None, greedy: bool = False,
         seed: int = 0, strip: Path | None = None) -> dict:
    """Play `episodes` episodes; `video`: an MP4 of all of them; `strip`: a PNG filmstrip of
    the first (8 screens from its start to its end)."""
    import torch
    from ale_py.vector_env import AtariVectorEnv

    from mbpaac.agent.envs import AtariVec, env_settings

    net, cfg, blob = load_policy(run_dir)
    torch.manual_seed(seed)  # sampled actions: the same seed plays the same game
    cfg = {**cfg, "env_threads": 1}
    env = AtariVec(cfg, n_envs=1, seed=seed, max_frames=cfg["eval_max_frames"])
    obs = env.reset()
    screen = writer = None
    shots: list[tuple[np.ndarray, int, float]] = []   # the first episode's screens, thinned
    every = 1
    if video is not None or strip is not None:
        import imageio.v2 as imageio

        rgb = env_settings(cfg)
        rgb.update(stack_num=1, img_height=210, img_width=160, grayscale=False,
                   max_num_frames_per_episode=cfg["eval_max_frames"])
        screen = AtariVectorEnv(rgb.pop("game"), 1, num_threads=1, **rgb)
        frame = screen.reset(seed=seed)[0][0, -1]
    if video is not None:
        Path(video).parent.mkdir(parents=True, exist_ok=True)
        writer = imageio.get_writer(str(video), fps=FPS, codec="libx264", quality=7,
                                    macro_block_size=1)
    returns, steps, frames, score, frame = [], 0, 0, 0.0, None
    try:
        with torch.no_grad():
            while len(returns) < episodes:
                logits, _ = net(torch.from_numpy(obs))
                action = (logits.argmax(-1) if greedy else
                          torch.multinomial(torch.softmax(logits, -1), 1).squeeze(1)).numpy()
                obs, _, done = env.step(action)
                steps += 1
                score = float(env.returns[0]) if not done[0] else score
                before = frame
                if screen is not None:
                    frame = screen.step(action.astype(np.int32))[0][0, -1]
                finished = env.pop_finished()
                if strip is not None and not returns and (finished or steps % every == 0):
                    # an episode's last screen is the one before the env's auto-reset
                    shots.append(((before if finished else frame).copy(), steps,
                                  finished[0][1] if finished else score))
                    if len(shots) > 512:  # bounded memory on long episodes: keep every other
                        shots, every = shots[::2], every * 2
                if finished:
                    score = finished[0][1]
                    returns.append(score)
                    print(f"episode {len(returns)}: return {score:g} ({finished[0][2]} steps)")
                if writer is not None:
                    big = frame.repeat(SCALE, 0).repeat(SCALE, 1)
                    side = _strip(big.shape[0], [f"{cfg['game']}", f"episode {len(returns) + (0 if finished else 1)}",
                                                 f"step {steps}", f"score {score:g}",
                                                 "greedy" if greedy else "sampled"])
                    writer.append_data(np.concatenate([big, side], 1))
                    frames += 1
                if finished:
                    score = 0.0
    finally:
        env.close()
        if screen is not None:
            screen.close()
        if writer is not None:
            writer.close()
    if strip is not None and shots:
        import imageio.v2 as imageio

        Path(strip).parent.mkdir(parents=True, exist_ok=True)
        imageio.imwrite(str(strip), filmstrip(shots))
    print(f"mean return over {episodes} episodes: {np.mean(returns):g}")
    return {"returns": returns, "mean": float(np.mean(returns)), "steps": steps,
            "frames": frames, "policy_step": blob["step"]}
