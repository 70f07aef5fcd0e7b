"""Build of the ament_python package robosalmon_ros (colcon, pip and ``ros2 run`` layouts)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'robosalmon_ros'
VERSION = '0.1.0'  # keep equal to <version> in package.xml (test/test_install.py checks)

# Executables: one 'name = module:function' per line. colcon installs them to
# install/robosalmon_ros/lib/robosalmon_ros/<name> (setup.cfg), pip to <venv>/bin/<name>.
CONSOLE_SCRIPTS = [
    'robosalmon = robosalmon_ros.cli:main',
    'plant_simulator = robosalmon_ros.nodes.plant_simulator:main',
    'world_clock = robosalmon_ros.nodes.world_clock:main',
    'tail_servo_driver = robosalmon_ros.nodes.tail_servo_driver:main',
    'heading_controller = robosalmon_ros.nodes.heading_controller:main',
    'los_guidance = robosalmon_ros.nodes.los_guidance:main',
    'current_disturbance = robosalmon_ros.nodes.current_disturbance:main',
    'mcap_recorder = robosalmon_ros.nodes.mcap_recorder:main',
    'mcap_replayer = robosalmon_ros.nodes.mcap_replayer:main',
    'foxglove_bridge = robosalmon_ros.nodes.foxglove_bridge:main',
    'hardware_bridge = robosalmon_ros.nodes.hardware_bridge:main',
]

setup(
    name=PACKAGE,
    version=VERSION,
    packages=find_packages(exclude=['test', 'test.*', 'bench', 'bench.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (f'share/{PACKAGE}/config', sorted(glob('config/*.yaml'))),
        (f'share/{PACKAGE}/config/scenarios', sorted(glob('config/scenarios/*.yaml'))),
        (f'share/{PACKAGE}/config/studies', sorted(glob('config/studies/*.yaml'))),
        (f'share/{PACKAGE}/config/models', sorted(glob('config/models/*.yaml'))),
        (f'share/{PACKAGE}/config/foxglove', sorted(glob('config/foxglove/*.json'))),
        (f'share/{PACKAGE}/urdf', sorted(glob('urdf/*.urdf'))),
        (f'share/{PACKAGE}/launch', sorted(glob('launch/*.py'))),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='RoboSalmon maintainers',
    maintainer_email='robosalmon@example.com',
    description='ROS 2 autonomy stack and simulator for the RoboSalmon biomimetic AUV.',
    license='MIT',
    python_requires='>=3.10',
    entry_points={
        'console_scripts': CONSOLE_SCRIPTS,
    },
)
