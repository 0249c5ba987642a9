"""What machine a measurement was taken on (stamped into benchmark results)."""

from __future__ import annotations

import datetime
import os
import platform
import sys
from typing import Any

import mujoco
import numpy as np


def machine_info() -> dict[str, Any]:
    """Platform, CPU model and count, Python, MuJoCo and NumPy versions, UTC date."""
    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return {
        "platform": platform.platform(),
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "python": sys.version.split()[0],
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }
