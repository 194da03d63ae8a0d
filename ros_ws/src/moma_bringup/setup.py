from glob import glob

from setuptools import find_packages, setup

package_name = "moma_bringup"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["dashboard_page/*"]},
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
    description="Stack launcher, preference tool and launch files of the MOMA stack",
    license="Apache-2.0",
    entry_points={"console_scripts": ["stack = moma_bringup.stack:main", "pref = moma_bringup.pref:main",
                                      "record = moma_bringup.record:main", "dashboard = moma_bringup.dashboard:main"]},
)
