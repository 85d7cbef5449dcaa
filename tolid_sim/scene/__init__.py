"""Procedural driving scenes built with MjSpec: recipes, assets, motion (imports mujoco)."""
