"""fleet-launch internals: processes and ports, the live ground-station view, the run folder."""
