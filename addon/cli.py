"""Command-line interface: ``multilayer-skin <command> …`` (also ``python -m multilayer_skin``).

Every command validates its input first; bad input prints one line naming the
file/field and the reason to stderr and exits with status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Callable, Sequence

import numpy as np

from .errors import InputError


def parse_floats(text: str, field: str) -> list[float]:
    """Comma-separated numbers, e.g. ``0,0.1,0.5``."""
    try:
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise InputError(f"expected comma-separated numbers, got {text!r}", where=field) from None
    if not values:
        raise InputError("expected at least one number", where=field)
    return values


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse's own errors: usage + message, exit 2
        self.print_usage(sys.stderr)
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        sys.exit(2)


def _emit(payload: dict, as_json: bool, text: Callable[[], str]) -> None:
    if as_json:
        json.dump(payload, sys.stdout, allow_nan=False)
        sys.stdout.write("\n")
    else:
        sys.stdout.write(text())


# --------------------------------------------------------------------------- profile
def _add_profile(sub) -> None:
    p = sub.add_parser("profile", help="radial reflectance/transmittance profile of a layer stack")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--stack", metavar="FILE.toml", help="stack file (see README, stack files)")
    p.add_argument("--r-mm", metavar="R0,R1,…", help="radii in mm (default: 128 radii chosen by tolerance)")
    p.add_argument("--model", default="multipole", help="multipole (default) | dipole")
    p.add_argument("--combine", default="aware", help="aware (default) | symmetric")
    p.add_argument("--tolerance", type=float, default=1e-4, help="relative error target of the totals (1e-4)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_profile, source_group=src)


def _profile_table(prof) -> str:
    lines = [f"model {prof.model}, combine {prof.combine}, {prof.timing_ms:.1f} ms"]
    lines += [f"warning: {w}" for w in prof.warnings]
    head = "".join(f"{c:>12}" for c in prof.channels)
    lines.append(f"{'':>14}{head}")
    lines.append(f"{'R_total':>14}" + "".join(f"{v:12.5f}" for v in prof.R_total))
    lines.append(f"{'T_total':>14}" + "".join(f"{v:12.5f}" for v in prof.T_total))
    lines.append(f"{'r (mm)':>14}  R(r) in 1/mm²")
    n = prof.r_mm.size
    idx = range(n) if n <= 24 else sorted(set(np.linspace(0, n - 1, 24).astype(int)))
    for i in idx:
        lines.append(f"{prof.r_mm[i]:14.5g}" + "".join(f"{prof.R[c, i]:12.4e}" for c in range(len(prof.channels))))
    return "\n".join(lines) + "\n"


def _cmd_profile(args) -> int:
    from .profile import compute_profile

    stack = resolve_stack(args)
    r = parse_floats(args.r_mm, "--r-mm") if args.r_mm else None
    prof = compute_profile(stack, r, model=args.model, combine=args.combine, tolerance=args.tolerance)
    _emit(prof.to_json(), args.json, lambda: _profile_table(prof))
    return 0


def resolve_stack(args):
    """The stack named by --stack (later: --preset or skin parameters)."""
    from .stackfile import load_stack

    if getattr(args, "stack", None):
        return load_stack(args.stack)
    raise InputError("give --stack FILE.toml", where=args.command)


# --------------------------------------------------------------------------- main
COMMANDS: list[Callable] = [_add_profile]


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="multilayer-skin", description="Layered skin subsurface scattering for Blender/Cycles.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for add in COMMANDS:
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``multilayer-skin`` console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except InputError as exc:
        print(f"multilayer-skin {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"multilayer-skin {args.command}: error: {exc.filename or ''}: {exc.strerror}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
