"""The sample project that ships inside the package: 21 Bandai-Namco clips, a config, a script.

It lives in ``mlmg/data/`` so that ``mlmg demo`` works from any folder after ``pip install``,
and ``mlmg init --example DIR`` copies it out for a user to edit. The clips are CC BY-NC 4.0
(their LICENSE and README travel with every copy); the code is MIT.
"""

from __future__ import annotations

import shutil
from importlib import resources
from pathlib import Path

from mlmg.errors import MlmgError

CONFIG = "bandai.toml"
SCRIPT = "demo.ms"
CLIPS = "bandai-namco-1"


def sample_dir() -> Path:
    """The installed sample folder (config, demo script, clips with their LICENSE)."""
    folder = Path(str(resources.files("mlmg") / "data"))
    if not (folder / CONFIG).is_file():
        raise MlmgError(f"the sample project is missing from this installation ({folder / CONFIG})")
    return folder


def sample_config() -> Path:
    return sample_dir() / CONFIG


def sample_script() -> Path:
    return sample_dir() / SCRIPT


def copy_sample(dest: str | Path) -> Path:
    """Copy the sample project into ``dest`` (new or empty) and return the copied config's path.

    The config names its clip folder relatively, so the copy builds from wherever it is.
    """
    dest = Path(dest)
    if dest.exists() and (not dest.is_dir() or any(dest.iterdir())):
        raise MlmgError(f"{dest}: not an empty folder; give a new or empty one for the sample project")
    src = sample_dir()
    dest.mkdir(parents=True, exist_ok=True)
    for name in (CONFIG, SCRIPT):
        shutil.copy2(src / name, dest / name)
    shutil.copytree(src / CLIPS, dest / CLIPS, ignore=shutil.ignore_patterns("__pycache__"))
    return dest / CONFIG
