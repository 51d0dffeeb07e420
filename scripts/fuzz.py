"""Long robustness run: random valid stacks through every model, failures counted by class.

    .venv/bin/python scripts/fuzz.py [--stacks 10000] [--slow-stacks 300] [--seed 1] [--seconds 30] [--json OUT]

The fast models (multipole, multipole-ad, dipole on one semi-infinite layer) get ``--stacks`` stacks, the
slower ones (pbd, pbd-ad, transport) ``--slow-stacks``. Ranges and invariants: :mod:`addon.studies.robustness`.
The README's "Robustness" section quotes the last run.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter, defaultdict

import numpy as np

FAST = ("multipole", "multipole-ad", "dipole")
SLOW = ("pbd", "pbd-ad", "transport")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--stacks", type=int, default=10_000)
    ap.add_argument("--slow-stacks", type=int, default=300)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--seconds", type=float, default=30.0, help="time bound per case")
    ap.add_argument("--models", default=",".join(FAST + SLOW))
    ap.add_argument("--json", help="write the summary and every failing case here")
    args = ap.parse_args(argv)

    from multilayer_skin.addon.physics.stackfile import stack_to_dict
    from multilayer_skin.addon.studies.robustness import random_stack, run_case

    models = [m.strip() for m in args.models.split(",") if m.strip()]
    summary, failures, times = {}, [], defaultdict(list)
    t_all = time.perf_counter()
    for model in models:
        n = args.stacks if model in FAST else args.slow_stacks
        rng = np.random.default_rng([args.seed, sum(map(ord, model))])
        kinds = Counter()
        for i in range(n):
            # the dipole describes one semi-infinite layer: give it one
            stack = random_stack(rng, n_layers=1, semi_infinite=True) if model == "dipole" else random_stack(rng)
            out = run_case(stack, model, args.seconds)
            kinds[out.kind] += 1
            times[model].append(out.seconds)
            if out.kind not in ("ok", "refused"):
                failures.append({"model": model, "kind": out.kind, "detail": out.detail, "seconds": out.seconds,
                                 "stack": stack_to_dict(stack)})
                print(f"{model} #{i}: {out.kind}: {out.detail}", file=sys.stderr, flush=True)
        t = np.array(times[model])
        summary[model] = {"stacks": n, **dict(kinds), "median_s": float(np.median(t)), "max_s": float(t.max())}
        print(f"{model:<14}{n:>7} stacks  " + "  ".join(f"{k} {v}" for k, v in sorted(kinds.items()))
              + f"  median {np.median(t) * 1e3:.0f} ms, max {t.max():.1f} s", flush=True)
    classes = Counter((f["model"], f["kind"], f["detail"].split(":")[0]) for f in failures)
    print(f"total {time.perf_counter() - t_all:.0f} s; failure classes:")
    for (model, kind, what), count in sorted(classes.items()):
        print(f"  {model:<14}{kind:<10}{count:>5}  {what}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"seed": args.seed, "seconds": args.seconds, "summary": summary, "failures": failures}, fh,
                      indent=1)
    return 0 if not failures else 1


if __name__ == "__main__":
    sys.exit(main())
