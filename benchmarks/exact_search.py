"""The exact line search's minimum alone (issue 4; `mjx_quad.line_search`): the pairs' form
(`minimise`, materialised row terms: the CPU's) against the sorted kinks' three forms
(`minimise_sorted`: the sort carries the four terms, "terms", the GPU's default; their order
alone, "index"; or two terms, one signed, "signed"), vmapped over `--batch` random problems of
`--rows` rows (a third of them with Jv = 0, as contacts off the floor). Prints one table: compile
seconds, best and median milliseconds of `--calls` calls. The first form runs again last, to show
the machine's drift.

    python benchmarks/exact_search.py --batch 16384 --calls 30
"""

import argparse
import functools
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax  # noqa: E402
import numpy as np  # noqa: E402

from mjx_quad import line_search  # noqa: E402

import timing  # noqa: E402  (benchmarks/timing.py)


def problems(batch: int, rows: int, seed: int = 0):
    """(Jaref, Jv, D, always, Gauss linear and quadratic terms) of `batch` random searches."""
    g = np.random.default_rng(seed)
    jv = g.normal(size=(batch, rows)) * (g.random((batch, rows)) > 1 / 3)
    always = np.zeros((batch, rows), bool)
    return tuple(np.asarray(a, t) for a, t in (
        (g.normal(size=(batch, rows)), np.float32), (jv, np.float32),
        (10 ** g.uniform(0, 3, (batch, rows)), np.float32), (always, bool),
        (-np.abs(g.normal(size=batch)), np.float32), (np.abs(g.normal(size=batch)), np.float32)))


FORMS = {"pairs": functools.partial(line_search.minimise, materialise=True),
         **{f"sorted:{f}": functools.partial(line_search.minimise_sorted, form=f)
            for f in ("terms", "index", "signed")}}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--rows", type=int, default=76)
    ap.add_argument("--calls", type=int, default=30)
    a = ap.parse_args()
    if min(a.batch, a.rows, a.calls) < 1:
        sys.exit("--batch, --rows and --calls must be positive")
    args = [jax.device_put(x) for x in problems(a.batch, a.rows)]
    print(f"{a.batch} problems of {a.rows} rows, {a.calls} calls, device "
          f"{jax.devices()[0].device_kind}\n\n| search | compile (s) | best (ms) | median (ms) |\n"
          "|---|---|---|---|")
    first = None
    for name in [*FORMS, "pairs"]:
        alpha, compile_s, best, median = timing.piece(FORMS[name], args, a.calls)
        first = alpha if first is None else first
        same = float(np.max(np.abs(alpha - first) / (1 + np.abs(first))))
        print(f"| {name} | {compile_s:.2f} | {best:.3f} | {median:.3f} |"
              + (f" (differs by {same:.1e})" if same else ""), flush=True)


if __name__ == "__main__":
    main()
