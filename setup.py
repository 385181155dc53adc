from glob import glob

from setuptools import find_packages, setup

package_name = 'dosc_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', sorted(glob('config/*.yaml'))),
        ('share/' + package_name + '/config/studies', sorted(glob('config/studies/*.yaml'))),
        ('share/' + package_name + '/config/models', sorted(glob('config/models/*.xml'))),
        ('share/' + package_name + '/config/tuning', sorted(glob('config/tuning/*.yaml'))),
    ],
    install_requires=[
        'numpy',
        'scipy',
        'matplotlib',
        'pyyaml',
        'dask[distributed]',
        'tqdm',
        'pandas',
        'pyarrow',
        'jsonschema',
        'rosbags>=0.10',
        'mujoco>=3.1',
        'optuna>=5.0',
        'cmaes',           # optuna's CmaEsSampler (tune's sampler: cmaes)
    ],
    extras_require={
        'test': ['pytest', 'pytest-xdist', 'hypothesis', 'ruff', 'mcap', 'mcap-ros2-support'],
    },
    zip_safe=True,
    maintainer='dosc_ros developers',
    maintainer_email='dev@dosc-ros.local',
    description=(
        'Adaptive neural DSC with disturbance observers and an auxiliary system '
        'for input delay and dead-zone, as ROS 2 nodes'
    ),
    license='Apache-2.0',
    tests_require=['pytest'],
    python_requires='>=3.10',
    entry_points={
        'console_scripts': [
            'dosc-ros = dosc_ros.cli:main',
            'plant_node = dosc_ros.nodes.plant_node:main',
            'actuator_node = dosc_ros.nodes.actuator_node:main',
            'controller_node = dosc_ros.nodes.controller_node:main',
            'mujoco_plant_node = dosc_ros.nodes.mujoco_plant_node:main',
        ],
        # Plants by name (the `plant` parameter); a package of one's own adds its plants to
        # this group the same way (docs/own-plant.md).
        'dosc_ros.plants': [
            'example1 = dosc_ros.core.plants:example1_plant',
            'example2 = dosc_ros.core.plants:example2_plant',
            'example2-shifted-disturbance = dosc_ros.core.plants:example2_shifted_plant',
        ],
    },
)
