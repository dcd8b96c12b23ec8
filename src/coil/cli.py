"""The ``coil`` command line.

``coil demo`` runs an environment's scripted pilot, reports how often it makes the goal
interaction, and can save a film strip of one episode.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

import coil
from coil.envs.pilots import PILOTS, pilot_for


def demo(args: argparse.Namespace) -> dict:
    """Run the scripted pilot for ``args.episodes`` episodes; optionally save a film strip."""
    render_mode = "rgb_array" if args.frames else None
    env = gym.make(args.env, num_objects=args.num_objects, render_mode=render_mode)
    pilot = pilot_for(env)
    successes, first_success = 0, []
    for episode in range(args.episodes):
        obs, info = env.reset(seed=args.seed + episode)
        frames = [env.render()] if args.frames and episode == 0 else None
        done, t, hit = False, 0, None
        while not done:
            obs, reward, terminated, truncated, info = env.step(pilot(obs))
            done, t = terminated or truncated, t + 1
            if info["is_success"] and hit is None:
                hit = t
            if frames is not None and (t % args.frame_every == 0 or done):
                frames.append(env.render())
        successes += hit is not None
        if hit is not None:
            first_success.append(hit)
        if frames is not None:
            save_strip(frames, Path(args.frames))
    env.close()
    return {
        "env": args.env,
        "num_objects": args.num_objects,
        "episodes": args.episodes,
        "success_rate": successes / args.episodes,
        "mean_steps_to_success": float(np.mean(first_success)) if first_success else None,
        "frames": args.frames,
    }


def save_strip(frames: list[np.ndarray], path: Path, per_row: int = 6) -> None:
    """Tile frames into rows of ``per_row`` and save them as one PNG."""
    from coil.envs.rendering import import_pygame

    pygame = import_pygame()
    h, w, _ = frames[0].shape
    rows = -(-len(frames) // per_row)
    strip = np.full((rows * h, min(len(frames), per_row) * w, 3), 255, dtype=np.uint8)
    for k, frame in enumerate(frames):
        r, c = divmod(k, per_row)
        strip[r * h : (r + 1) * h, c * w : (c + 1) * w] = frame
    path.parent.mkdir(parents=True, exist_ok=True)
    pygame.image.save(pygame.surfarray.make_surface(np.transpose(strip, (1, 0, 2))), str(path))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="coil", description=coil.__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"coil {coil.__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("demo", help="run an environment's scripted pilot and report its success rate")
    p.add_argument("--env", default="coil/StackingBox-v0", choices=sorted(PILOTS), help="environment id")
    p.add_argument("--num-objects", type=int, default=4, help="number of objects (2 to 8)")
    p.add_argument("--episodes", type=int, default=20, help="episodes to run")
    p.add_argument("--seed", type=int, default=0, help="seed of the first episode")
    p.add_argument("--frames", default=None, help="save a film strip of the first episode to this PNG")
    p.add_argument("--frame-every", type=int, default=6, help="steps between film-strip frames")
    p.set_defaults(run=demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        result = args.run(args)
    except ValueError as err:
        print(f"coil {args.command}: error: {err}", file=sys.stderr)
        return 2
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
