"""Give a published group made before the shift check its check (issue 35, item 4): rerun its HiRes
and one more method with the same configuration and seed, then copy the rerun's check into the
published group file, once the other method's Table 1 row proves the rerun is the published run
bit for bit (vipfluid/eval/groups.py, backfill_shift):

    vipfluid eval --preset paper --scenes single-dam --n-star 16000 --seed 0 --seeds 1 \\
        --methods hires,lores --out runs/shift-sd16-0
    python scripts/eval_backfill_shift.py --rerun runs/shift-sd16-0 --into docs/results/eval-paper-next

then rebuild the published directory as usual (vipfluid eval --merge ... --report, publish_eval.py).
"""
import argparse
import sys
from pathlib import Path

from vipfluid.config import ConfigError
from vipfluid.eval.groups import backfill_shift


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rerun", required=True, type=Path, help="the rerun's evaluation directory (vipfluid eval --out)")
    ap.add_argument("--into", required=True, type=Path, help="the published evaluation (groups/SCENE@N/seedS.json)")
    ap.add_argument("--rel-tol", type=float, default=0.0,
                    help="accept rows that differ by at most this share of each value (a rerun on another CPU; "
                         "recorded with the check); default 0: the same bits")
    a = ap.parse_args(argv)
    if not (0.0 <= a.rel_tol < 0.1):
        print(f"error: --rel-tol: expected a share in [0, 0.1), got {a.rel_tol}", file=sys.stderr)
        return 2
    try:
        lines = backfill_shift(a.rerun, a.into, a.rel_tol)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print("\n".join(lines) or "nothing to fill: every published group of the rerun has its shift check")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
