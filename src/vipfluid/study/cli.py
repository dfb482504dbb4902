"""`vipfluid study` (issue 7): argument parsing and dispatch. Keep imports here light (no Taichi at import)."""
from __future__ import annotations


def add_parser(sub) -> None:
    sub.add_parser("study", help="(in progress, issue 7)")


def run(args) -> int:
    raise SystemExit("vipfluid: error: `study` is not implemented yet")
