"""RGB-D."""
