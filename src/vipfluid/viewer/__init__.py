"""viewer (issue 7)."""
