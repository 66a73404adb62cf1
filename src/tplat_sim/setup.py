from setuptools import find_packages, setup

package_name = "tplat_sim"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={"tplat_sim": ["py.typed"], "tplat_sim.scenes": ["*.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", ["config/hardware.yaml", "config/camera.yaml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="tplat developers",
    maintainer_email="tplat-dev@example.org",
    description="Simulated T-Platform rig, its analyses, and their tplat verbs",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "hardware_node = tplat_sim.ros.hardware_node:main",
            "camera_node = tplat_sim.ros.camera_node:main",
            "recorder = tplat_sim.ros.recorder:main",
        ],
        # the verbs this package adds to the tplat command (tplat_sensing.cli: one group per package, as ros2cli)
        "tplat.commands": ["sim = tplat_sim.cli:register"],
    },
)
