"""study (issue 7)."""
