"""Package list: the code packages plus the repository's preset folders shipped inside the wheel.

`sensors/` and `scenes/` live at the repository root (they are data, edited by users); in a wheel they
become `tolid_sim/_sensors` and `tolid_sim/_scenes`, which `tolid_sim.presets` finds either way.
"""

from setuptools import find_packages, setup

setup(
    packages=find_packages(include=["tolid_sim", "tolid_sim.*", "tolid", "tolid.*"])
    + ["tolid_sim._sensors", "tolid_sim._scenes", "tolid_sim._scenes.assets"],
    package_dir={
        "tolid_sim._sensors": "sensors",
        "tolid_sim._scenes": "scenes",
        "tolid_sim._scenes.assets": "scenes/assets",
    },
    package_data={
        "tolid_sim._sensors": ["*.yaml"],
        "tolid_sim._scenes": ["*.yaml"],
        "tolid_sim._scenes.assets": ["*"],
        "tolid": ["configs/*.yaml"],
    },
)
