"""Each task's assembly: its features, reference, cascade and options."""
