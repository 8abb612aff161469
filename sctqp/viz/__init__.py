"""Visual checks: matplotlib figures (files) and meshcat scenes (offline HTML); back-ends load lazily."""

from sctqp.viz.figures import plot_rollout, plot_skill
from sctqp.viz.meshcat_scene import SkillScene

__all__ = ["SkillScene", "plot_rollout", "plot_skill"]
