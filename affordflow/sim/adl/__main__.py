"""`python -m affordflow.sim.adl generate --scenes N --out DIR [--seed S --image-size 224]`"""

from __future__ import annotations

import sys
import time

from affordflow.errors import ArgumentParser, UserError, run_cli


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog="python -m affordflow.sim.adl", description="ADL benchmark data tools")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=ArgumentParser)
    gen = commands.add_parser("generate", help="render a dataset of N scenes into DIR")
    gen.add_argument("--scenes", type=int, required=True, help="number of scenes (each labels all 10 tasks)")
    gen.add_argument("--out", required=True, help="output directory (must be empty or absent)")
    gen.add_argument("--seed", type=int, default=0)
    gen.add_argument("--image-size", type=int, default=224, help="square image size in pixels")
    gen.add_argument("--overwrite", action="store_true", help="replace a non-empty --out")
    args = parser.parse_args(argv)

    from affordflow.sim.adl.generate import generate_dataset

    start = time.perf_counter()
    try:
        out = generate_dataset(args.out, args.scenes, seed=args.seed, image_size=args.image_size, overwrite=args.overwrite)
    except FileExistsError as err:
        raise UserError(str(err)) from err
    seconds = time.perf_counter() - start
    print(f"wrote {args.scenes} scenes to {out} in {seconds:.1f} s ({args.scenes / seconds:.2f} scenes/s)")
    return 0


def entry(argv: list[str] | None = None) -> int:
    """The command line: a user error is one line on stderr and exit code 2."""
    return run_cli(main, argv, prog="affordflow.sim.adl")


if __name__ == "__main__":
    sys.exit(entry())
