from glob import glob

from setuptools import find_packages, setup

package_name = "moma_agents"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/launch", glob("launch/*.launch.py")),
    ],
    install_requires=["setuptools"],
    extras_require={"test": ["pytest"]},
    zip_safe=True,
    maintainer="MOMA developers",
    maintainer_email="dev@moma.local",
    description="Decentralised preference-conditioned policy node, one per agent (limb group)",
    license="Apache-2.0",
    entry_points={"console_scripts": ["policy_node = moma_agents.policy_node:main"]},
)
