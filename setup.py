"""gpc_ros: an ament_python package, installable with pip or built with colcon."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'gpc_ros'

NODES = [
    'plant',
    'estimator',
    'controller',
    'supervisor',
    'scenario',
    'recorder',
    'relay',
    'sampler',
    'outside_sim',
]

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(include=['gpc_ros', 'gpc_ros.*', 'plant_sim', 'plant_sim.*']),
    package_data={'gpc_ros': ['py.typed'], 'plant_sim': ['py.typed']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/params', sorted(glob('params/*.yaml'))),
        ('share/' + package_name + '/launch', sorted(glob('launch/*.py'))),
    ],
    python_requires='>=3.10',
    install_requires=[
        'numpy',
        'scipy',
        'daqp>=0.11',
        'pyyaml',
        'rosbags',
        'mcap',
        'matplotlib',
        'tqdm',
    ],
    extras_require={
        # The ROS 2 Jazzy wheels from PyPI; a full ROS 2 install provides these itself.
        'ros': ['ros-jazzy-rclpy[fastrtps]', 'ros-jazzy-common-interfaces', 'ros-jazzy-std-msgs'],
        'test': [
            'pytest',
            'pytest-xdist',
            'hypothesis',
            'ruff',
            'mypy',
            'types-PyYAML',
            'colcon-common-extensions',
            'mcap-ros2-support',
            # stacks (Python and native) of a node that does not stop: test/node_stop_cycles.py
            'py-spy>=0.3',
        ],
    },
    zip_safe=True,
    maintainer='gpc_ros developers',
    maintainer_email='gpc_ros@example.org',
    description='Self-tuning GPC, pole placement and PID for process control (McIntosh 1988).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': ['gpc-ros = gpc_ros.cli.main:main']
        # gpc_ros.nodes.entry takes the stop signals over before it imports the node module
        + [f'{node} = gpc_ros.nodes.entry:{node}' for node in NODES],
    },
)
