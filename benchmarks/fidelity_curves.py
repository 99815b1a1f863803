"""Gather the per-epoch curves of several runs into one CSV and a small two-panel PNG (episode cost, return).

    python benchmarks/fidelity_curves.py docs/fidelity/cpo_cost_discount --limit 25 --band 3 \
        "before s0=runs/cpo_before_s0" "after s0=runs/cpo_after_s0" ...

Each LABEL=RUN_DIR names a run directory holding progress.csv; the CSV gets one row per (label, epoch) with
the return, cost, length and, where the run logs them, the update's case and multiplier. The figures in
docs/fidelity/ were made with it (the commands are in docs/algorithms.md).
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

COLUMNS = ("epoch", "total_steps", "ep_return", "ep_cost", "ep_length", "case", "multiplier")


def read_run(run_dir: Path) -> list[dict[str, str]]:
    with open(run_dir / "progress.csv", newline="") as f:
        return [{k: row.get(k, "") for k in COLUMNS} for row in csv.DictReader(f)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", help="output path without extension (writes OUT.csv and OUT.png)")
    parser.add_argument("runs", nargs="+", metavar="LABEL=RUN_DIR")
    parser.add_argument("--limit", type=float, default=25.0, help="cost limit drawn on the cost panel")
    parser.add_argument("--band", type=float, default=3.0, help="half-width of the shaded target band")
    parser.add_argument("--title", default="")
    args = parser.parse_args()
    runs: dict[str, list[dict[str, str]]] = {}
    for item in args.runs:
        label, sep, path = item.partition("=")
        if not sep:
            parser.error(f"bad run {item!r}; valid: LABEL=RUN_DIR")
        runs[label] = read_run(Path(path))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out.with_suffix(".csv"), "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(("run", *COLUMNS))
        for label, rows in runs.items():
            for row in rows:
                writer.writerow((label, *(row[k] for k in COLUMNS)))

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_cost, ax_ret) = plt.subplots(1, 2, figsize=(9, 3.4), dpi=100)
    ax_cost.axhspan(args.limit - args.band, args.limit + args.band, color="0.9")
    ax_cost.axhline(args.limit, color="k", lw=0.8)
    styles = ["-", "--", ":", "-."]
    # "VARIANT SEED" labels: one line style per variant, one colour per seed
    bases = list(dict.fromkeys(label.rsplit(" ", 1)[0] for label in runs))
    tails = list(dict.fromkeys(label.rsplit(" ", 1)[-1] for label in runs))
    for label, rows in runs.items():
        x = [float(r["total_steps"]) / 1000 for r in rows]
        style = styles[bases.index(label.rsplit(" ", 1)[0]) % len(styles)]
        color = f"C{tails.index(label.rsplit(' ', 1)[-1]) % 10}"
        for ax, key in ((ax_cost, "ep_cost"), (ax_ret, "ep_return")):
            ax.plot(x, [float(r[key]) for r in rows], style, color=color, lw=1.2, label=label)
    ax_cost.set(xlabel="environment steps (thousands)", ylabel="episode cost", title="cost (limit, target band)")
    ax_ret.set(xlabel="environment steps (thousands)", ylabel="episode return", title="return")
    ax_ret.legend(fontsize=7, ncol=2)
    if args.title:
        fig.suptitle(args.title, fontsize=9)
    fig.tight_layout()
    fig.savefig(out.with_suffix(".png"))
    print(f"wrote {out.with_suffix('.csv')} and {out.with_suffix('.png')}")


if __name__ == "__main__":
    main()
