"""Copy a finished (or partial) `vipfluid eval` directory into the repository, small enough to track
(vipfluid/eval/publish.py):

    python scripts/publish_eval.py --src runs/eval --dst docs/results/eval-paper
"""
from vipfluid.eval.publish import main

if __name__ == "__main__":
    raise SystemExit(main())
