"""How much data each SINDYc library needs for the swing-up (issue 17, item 4).

    OMP_NUM_THREADS=1 python examples/swingup_data.py [--sizes 100,250,500,1000,2000] [--seeds 5] [--workers 2]

For each number of energy-pumping training samples, the ``swingup`` scenario runs the rational
circle library (``sindyc``) and the trigonometric one of degree 3 (``sindyc_trig``) on the same
seeds, each under NMPC (IPOPT, 120 steps) against the oracle, and this prints one line per library
and size: the share of seeds that swing up, the median cost ratio over those, and the median time
to upright.  The numbers in docs/swingup.md come from the default arguments.
"""

import argparse
import time

from idcontrol.scenarios import swingup

LIBRARIES = (("sindyc", "rational (degree 2, denominator)"), ("sindyc_trig", "trigonometric (degree 3)"))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", default="100,250,500,1000,2000")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args()
    print("| library | samples | swing up | cost ratio (median) | upright [s] (median) |")
    print("|---|---|---|---|---|")
    t0 = time.perf_counter()
    for n in (int(s) for s in args.sizes.split(",")):
        res = swingup.run(swingup.Config(identifiers=["sindyc", "sindyc_trig"], n_train=n, n_seeds=args.seeds),
                          workers=args.workers)
        for label, name in LIBRARIES:
            row = res.row(label)
            ratio = "-" if row["cost_ratio"] is None else f"{row['cost_ratio']:.4f}"
            up = "-" if row["time_to_upright"] is None else f"{row['time_to_upright']:.2f}"
            print(f"| {name} | {n} | {row['successes']} | {ratio} | {up} |", flush=True)
    print(f"\nwall time {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
