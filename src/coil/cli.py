"""The ``coil`` command line: ``train``, ``sweep``, ``eval``, ``plot``, ``analyze`` and ``demo``.

The options of ``coil train`` and ``coil sweep`` are generated from the config dataclasses
(``coil.config``): every field of ``TrainConfig`` is ``--field-name``, every field of the other
sections is ``--section-field-name`` (``--sac-gamma``, ``--net-hidden``, ...), with the field's
help text; ``coil sweep`` takes a list for each field of its grid (``GRID``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections import defaultdict
from pathlib import Path

import gymnasium as gym
import numpy as np

import coil
from coil.config import SECTIONS, RunConfig, TrainConfig
from coil.envs.pilots import PILOTS, pilot_for


def _parser_for(annotation: str):
    """An argparse type for a field annotated e.g. 'int', 'float | None', 'bool'."""
    optional = "None" in annotation
    base = annotation.split("|")[0].strip()

    def parse(text: str):
        if optional and text.lower() == "none":
            return None
        if base == "bool":
            if text.lower() in ("true", "1", "yes"):
                return True
            if text.lower() in ("false", "0", "no"):
                return False
            raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")
        try:
            return {"int": int, "float": float}.get(base, str)(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {base}{' or none' if optional else ''}, got {text!r}") from None

    parse.__name__ = base
    return parse


def option_name(section: str, field: str) -> str:
    name = field.replace("_", "-")
    return f"--{name}" if section == "train" else f"--{section}-{name}"


def add_field_option(group, section: str, f: dataclasses.Field, **kwargs) -> None:
    """The option of config field ``f``: its name, type, choices and metavar from the field;
    ``kwargs`` (dest, default, help, nargs) complete it."""
    choices = f.metadata.get("choices")
    metavar = None if choices else str(f.type).split("|")[0].strip().upper()
    group.add_argument(option_name(section, f.name), type=_parser_for(str(f.type)), metavar=metavar, choices=choices, **kwargs)


def add_config_options(parser: argparse.ArgumentParser, skip: tuple[str, ...] = ()) -> None:
    """An option per config field, but for the positional ENV_ID and the train fields in ``skip``."""
    for section, cls in SECTIONS.items():
        group = parser.add_argument_group(f"{section} options", cls.__doc__.strip().splitlines()[0])
        for f in dataclasses.fields(cls):
            if section == "train" and f.name in ("env_id", *skip):
                continue
            default = f.default if f.default is not dataclasses.MISSING else None
            add_field_option(group, section, f, dest=f"{section}.{f.name}", default=argparse.SUPPRESS, help=f"{f.metadata['help']} (default: {default})")


GRID = ("method", "seed", "num_objects")
"""The train fields that ``coil sweep`` takes a list of: its grid."""


def add_grid_options(parser: argparse.ArgumentParser) -> None:
    """``--method``, ``--seed`` and ``--num-objects`` as lists (``args.grid_method``, ...)."""
    fields = {f.name: f for f in dataclasses.fields(TrainConfig)}
    group = parser.add_argument_group("grid", "one run for every method, seed and number of objects")
    for name in GRID:
        f = fields[name]
        add_field_option(group, "train", f, dest=f"grid_{name}", nargs="+", default=[f.default], help=f"{f.metadata['help']}, one or more (default: {f.default})")


def config_from_args(args: argparse.Namespace) -> RunConfig:
    """RunConfig from the options given; anything not given keeps its default."""
    given = defaultdict(dict)
    for key, value in vars(args).items():
        if "." in key:
            section, field = key.split(".", 1)
            given[section][field] = value
    if getattr(args, "env_id", None):
        given["train"]["env_id"] = args.env_id
    return RunConfig(**{section: cls(**given[section]) for section, cls in SECTIONS.items()})


def train_command(args: argparse.Namespace) -> dict:
    from coil.plots import plot_runs
    from coil.trainer import read_config, train

    if args.resume:
        others = sorted(option_name(*k.split(".", 1)) for k in vars(args) if "." in k and k != "train.steps")
        if others or args.env_id:
            raise ValueError(f"--resume continues a run with its own config.json; only --steps may change it, got {', '.join(others) or args.env_id}")
        config = read_config(Path(args.resume))
        steps = getattr(args, "train.steps", config.train.steps)
        config = dataclasses.replace(config, train=dataclasses.replace(config.train, out=args.resume, steps=steps))
    else:
        config = config_from_args(args)
    result = train(config, resume=bool(args.resume), progress=not args.quiet)
    return {**result, "plot": str(plot_runs([Path(config.train.out)], Path(config.train.out) / "success.png"))}


def sweep_command(args: argparse.Namespace) -> dict:
    from coil.sweep import grid, grid_points, run_sweep, write_report

    base, out = config_from_args(args), Path(args.out)
    runs = grid(base, out, grid_points(args.grid_method, args.grid_seed, args.grid_num_objects))
    result = run_sweep(runs, out / "tune", address=args.address, cpus=args.cpus)
    write_report(out, out / "sweep", base.train.env_id.split("/")[-1], " ".join(args.command_line), methods=args.grid_method)
    if result["failed"]:
        errors = "; ".join(f"{name}: {error}" for name, error in result["failed"].items())
        raise ValueError(f"{len(result['failed'])} of {len(runs)} runs failed ({errors}); their logs are in {out / 'tune'}")
    if result["unfinished"]:
        raise KeyboardInterrupt(f"{', '.join(result['unfinished'])} unfinished; the same command resumes them")
    return {"out": str(out), **result, "report": str(out / "sweep.md")}


def eval_command(args: argparse.Namespace) -> dict:
    from coil.trainer import evaluate_run

    record = evaluate_run(Path(args.run_dir), args.episodes, not args.stochastic, args.num_objects, args.object_scale, args.first_seed)
    return {"run": str(args.run_dir), **record}


def plot_command(args: argparse.Namespace) -> dict:
    from coil.plots import plot_runs

    runs = [Path(r) for r in args.runs]
    png = Path(args.out) if args.out else (runs[0] / "success.png" if len(runs) == 1 else Path("success.png"))
    return {"plot": str(plot_runs(runs, png)), "runs": [str(r) for r in runs]}


def analyze_command(args: argparse.Namespace) -> str:
    from coil.analysis import analyze_run, format_table, write_csv

    rows = analyze_run(Path(args.run_dir), args.episodes, oracle_samples=args.oracle)
    path = write_csv(rows, Path(args.run_dir) / "analysis.csv")
    return f"{format_table(rows)}\n\nwritten to {path}"


def demo(args: argparse.Namespace) -> dict:
    """Run the scripted pilot for ``args.episodes`` episodes; optionally save a film strip."""
    render_mode = "rgb_array" if args.frames else None
    env = gym.make(args.env, num_objects=args.num_objects, render_mode=render_mode)
    pilot = pilot_for(env)
    first_success = []  # the step of each successful episode's first success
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
        if hit is not None:
            first_success.append(hit)
        if frames is not None:
            save_strip(frames, Path(args.frames))
    env.close()
    return {
        "env": args.env,
        "num_objects": args.num_objects,
        "episodes": args.episodes,
        "success_rate": len(first_success) / args.episodes,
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


def positive_int(text: str) -> int:
    """An argparse type: a whole number of at least 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors, like the commands' own: ``coil train: error: ...``."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="coil", description=coil.__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"coil {coil.__version__}")
    sub = parser.add_subparsers(dest="command", parser_class=Parser)

    p = sub.add_parser("train", help="train a goal-conditioned skill (the default command)")
    p.add_argument("env_id", nargs="?", default=None, help=f"environment id (default: {TrainConfig.env_id})")
    p.add_argument("--resume", metavar="DIR", default=None, help="continue the run in DIR from its checkpoint (with --steps N: up to N steps)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_config_options(p)
    p.set_defaults(handler=train_command)

    p = sub.add_parser("sweep", help="train a grid of runs (methods x seeds x numbers of objects) as Ray Tune trials, resumable; then a report")
    p.add_argument("env_id", nargs="?", default=None, help=f"environment id (default: {TrainConfig.env_id})")
    p.add_argument("--out", metavar="DIR", default="runs/sweep", help="DIR/<N>obj-<method>-s<seed>/ for each run, DIR/sweep.{md,csv,png} for the report, DIR/tune/ for Tune's records")
    p.add_argument("--address", default=None, help="run on an existing Ray cluster: auto, or its head's HOST:PORT (default: Ray on this machine only)")
    p.add_argument("--cpus", type=positive_int, default=None, help="CPUs that Ray on this machine may use, one per run at a time (default: every core)")
    add_grid_options(p)
    add_config_options(p, skip=(*GRID, "out"))
    p.set_defaults(handler=sweep_command)

    p = sub.add_parser("eval", help="evaluate a run's checkpoint, print JSON")
    p.add_argument("run_dir", metavar="DIR", help="a run directory written by coil train")
    p.add_argument("--num-objects", type=positive_int, default=None, help="evaluate on this many objects instead")
    p.add_argument("--object-scale", type=float, default=None, help="evaluate on objects of this size instead")
    p.add_argument("--episodes", type=positive_int, default=50, help="evaluation episodes")
    p.add_argument(
        "--first-seed", type=int, default=None, metavar="S",
        help="episode k resets with seed S + k (default: the episodes training evaluates on; 50000, say, gives episodes training never used)",
    )  # fmt: skip
    p.add_argument("--stochastic", action="store_true", help="sample actions from the policy instead of taking its mean (training's evaluations take the mean)")
    p.set_defaults(handler=eval_command)

    p = sub.add_parser("plot", help="draw success curves of runs (mean and spread over seeds) to PNG")
    p.add_argument("runs", nargs="+", help="run directories")
    p.add_argument("--out", default=None, help="PNG path (default: RUN/success.png for one run)")
    p.set_defaults(handler=plot_command)

    p = sub.add_parser("analyze", help="mean learned reward per state label of a run (the paper's Table 1)")
    p.add_argument("run_dir", metavar="DIR", help="a run directory written by coil train (Stacking Box or Magnetic Blocks)")
    p.add_argument("--episodes", type=positive_int, default=20, help="episodes the run's policy plays")
    p.add_argument("--oracle", type=int, default=0, metavar="K", help="also the exact counterfactual reward per label, over K states of B (0: not)")
    p.set_defaults(handler=analyze_command)

    p = sub.add_parser("demo", help="run an environment's scripted pilot and report its success rate")
    p.add_argument("--env", default="coil/StackingBox-v1", choices=sorted(PILOTS), help="environment id")
    p.add_argument("--num-objects", type=int, default=4, help="number of objects (2 to 8)")
    p.add_argument("--episodes", type=positive_int, default=20, help="episodes to run")
    p.add_argument("--seed", type=int, default=0, help="seed of the first episode")
    p.add_argument("--frames", default=None, help="save a film strip of the first episode to this PNG")
    p.add_argument("--frame-every", type=int, default=6, help="steps between film-strip frames")
    p.set_defaults(handler=demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser()
    try:
        args = parser.parse_args(argv or ["train"])  # plain `coil` is `coil train`
    except SystemExit as done:  # --help, --version, or a one-line usage error
        return int(done.code or 0)
    args.command_line = ["coil", *(argv or ["train"])]  # for records of how a result was made
    try:
        result = args.handler(args)
    except ValueError as err:
        print(f"coil {args.command}: error: {' '.join(str(err).split())}", file=sys.stderr)  # one line
        return 2
    except KeyboardInterrupt as stop:  # Ctrl-C: a run keeps its last checkpoint
        print(f"coil {args.command}: interrupted{': ' * bool(str(stop))}{stop}", file=sys.stderr)
        return 130
    print(result if isinstance(result, str) else json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
