"""Where the public laser logs live: read in place, never copied into the repository.

They sit in ``shared/datasets`` beside the checkout (``../shared/datasets``);
set ``EV3SLAM_DATASETS`` to point elsewhere.
"""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]

INTEL_LOG = "intel-corrected.log.gz"
BREEZY_EXP1 = "breezyslam-exp1.dat"
BREEZY_EXP2 = "breezyslam-exp2.dat"


def datasets_dir() -> Path:
    """The folder holding the shared datasets (it may not exist)."""
    configured = os.environ.get("EV3SLAM_DATASETS")
    return Path(configured) if configured else REPO_ROOT.parent / "shared" / "datasets"


def dataset_path(name: str) -> Path:
    """The path of one dataset file; FileNotFoundError says where it was looked for."""
    path = datasets_dir() / name
    if not path.is_file():
        raise FileNotFoundError(
            f"dataset {name} not found at {path}; put the shared datasets beside the checkout "
            "(../shared/datasets) or set EV3SLAM_DATASETS to their folder"
        )
    return path
