"""Run traces on disk, the episode video, and the self-contained HTML report built from a trace."""
