"""Stand-alone checks run as ``python -m gimbal_gym.tools.<name>``: ``demo`` (open-loop
throughput of a perturbed batch) and ``soak`` (memory stability over 10**9 steps)."""
