"""The leaderboard's scenario axes: command latencies, references and tracks.

Constants only, so that the command line's parser (``telesurg --help``) lists them
without importing the controllers behind :mod:`telesurg.leaderboard`.
"""

from __future__ import annotations

from typing import Any

__all__ = ["LATENCIES_MS", "REFERENCES", "TRACKS"]

#: Command latencies of the grid (ms): the paper's 0 and up to the 500 ms of the brief.
LATENCIES_MS = (0, 100, 250, 500)
#: References of the grid (``telesurg_env.references``).
REFERENCES = ("step", "sine", "triangle", "surgeon", "surgeon_sines")
#: Tracks: what else a scenario changes besides the command latency, IR noise and
#: reference (env kwargs; ``random_plant`` also wraps the env). ``command`` is the
#: default, latency on the command channel only.
TRACKS: dict[str, dict[str, Any]] = {
    "command": {},
    # 30 ms from controller to armature and 20 ms from encoder to controller (whole
    # periods at the default dt = 10 ms): a delay inside the loop, not only on the command.
    "loop_latency": {"actuation_latency_s": 0.03, "sensor_latency_s": 0.02},
    # An unknown plant per episode (telesurg_env.wrappers.RandomPlant).
    "random_plant": {},
    # The IR camera locks onto a stray source in 2 % of its frames.
    "ir_outliers": {"ir_camera": {"outlier_prob": 0.02}},
}
