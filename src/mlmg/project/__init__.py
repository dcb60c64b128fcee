"""The project: its TOML config, loading it with its clips, writing a starting config from a
folder, and the sample project that ships inside the package."""

from mlmg.project.config import ProjectConfig, load_config
from mlmg.project.load import Project, load_project

__all__ = ["Project", "ProjectConfig", "load_config", "load_project"]
