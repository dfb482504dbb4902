"""Run outputs: manifest, per-frame CSV, particle snapshots, VTK export (all written atomically)."""
from .output import RunWriter, machine_info, write_atomic, write_json_atomic

__all__ = ["RunWriter", "machine_info", "write_atomic", "write_json_atomic"]
