"""ament_python package lrmpc_ros: also a plain setuptools package (pip install -e .).

ROS 2 itself (rclpy, message packages) is deliberately not in install_requires: on a
system ROS 2 Jazzy install it comes from the distribution, and here from the venv
bootstrap in requirements.txt.
"""

from glob import glob

from setuptools import find_packages, setup

package_name = "lrmpc_ros"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(include=["lrmpc_ros*", "plant_sim_node*", "droop_node*"]),
    package_data={"lrmpc_ros.control": ["robust_gains.json"]},  # the stored robust designs
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml", "LICENSE"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        ("share/" + package_name + "/config/scenarios", glob("config/scenarios/*.yaml")),
        ("share/" + package_name + "/config/dds", glob("config/dds/*.xml")),
    ],
    install_requires=["setuptools", "numpy", "scipy", "osqp", "PyYAML"],
    zip_safe=True,
    maintainer="lrmpc_ros developers",
    maintainer_email="lrmpc-ros@example.org",
    description="Learning tube-based robust MPC for voltage control of islanded AC microgrids",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "lrmpc-launch = lrmpc_ros.apps.orchestrator.cli:main",
            "lrmpc-monitor = lrmpc_ros.apps.monitor.cli:main",
            "lrmpc-report = lrmpc_ros.apps.report.cli:main",
            "lrmpc-reproduce = lrmpc_ros.apps.reproduce.cli:main",
            "plant_sim = plant_sim_node.node:main",
            "gp_estimator = lrmpc_ros.nodes.gp_node:main",
            "lrmpc = lrmpc_ros.nodes.lrmpc_node:main",
            "droop = droop_node.node:main",
        ],
    },
)
