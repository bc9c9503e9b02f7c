"""Setuptools script of the ament_python package ``catheter_control``.

Installs, besides the Python package and its console scripts, the files an
ament/ROS 2 workspace expects under ``<prefix>/share``:

* the ament index marker ``share/ament_index/resource_index/packages/catheter_control``,
* ``share/catheter_control/package.xml``,
* every file of ``config/`` to ``share/catheter_control/config``,
* every file of ``launch/`` to ``share/catheter_control/launch``.

``setup.cfg`` puts the executables into ``<prefix>/lib/catheter_control`` for
``ros2 run``; with pip in a virtual environment they land in the venv's
``bin/`` as usual.
"""

from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'catheter_control'


# Every third-party distribution the package imports (an ast scan of catheter_control/;
# test/system/test_package_install.py keeps this list whole), with ranges that hold the pins of
# requirements.txt: from the oldest release known to work (the pinned minor release where nothing
# older was tried) to the next major (the next minor for 0.x releases).
#
# No ROS package is listed (rclpy, the message packages, ament_index_python, rosidl_adapter): each
# way of installing ROS 2 names them differently. The PyPI wheels are ros-jazzy-rclpy/ros-rclpy,
# an apt or source install puts them on PYTHONPATH under their ament names (rclpy, std_msgs: not
# PyPI projects). Whichever name were listed, a plain `pip install .` beside one of them would try
# to fetch the other, or a name that is no PyPI project (or worse, someone else's). ROS
# dependencies are declared where ROS tools read them: package.xml (rosdep), and requirements.txt
# pins the ROS wheels this venv uses.
INSTALL_REQUIRES = [
    'numpy>=1.24,<3',
    'scipy>=1.10,<2',
    'osqp>=1.0,<2',  # the slack-aware FK and the constrained inverse's QPs
    'PyYAML>=6.0,<7',  # parameter files, identification reports
    'numba>=0.60,<1',  # the Cosserat rod kernel (sim/rod/kernel.py)
    'matplotlib>=3.6,<4',  # demo and identification plots (3.6: Ubuntu 24.04's, for rosdep)
    'rosbags>=0.11,<0.12',  # bags: the recorder builds on its MCAP writer's internals
    'mcap>=1.6,<2',  # bag_recorder --reindex
    'zstandard>=0.26,<1',  # the recorder's zstd chunks, written through mcap
    'lz4>=4.4,<5',  # the recorder's lz4 chunks
    'canopen>=2.4,<3',  # the CANopen CiA 402 drive backend and the simulated slaves
    'python-can>=4.6,<5',
    'foxglove-sdk>=0.30,<0.31',  # foxglove_view
]

# What test/ imports besides the package's own requirements (and pytest); `pip install .[test]`.
TESTS_REQUIRE = [
    'pytest>=9.2',
    'hypothesis>=6.170',
    'websockets>=17.4',  # a Foxglove WebSocket client
    'mcap-ros2-support>=0.6,<0.7',  # reading the recorder's MCAP bags independently of rosbags
]


def _files(directory):
    """Return the regular files directly inside ``directory`` (sorted)."""
    return sorted(p for p in glob(os.path.join(directory, '*')) if os.path.isfile(p))


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', _files('config')),
        ('share/' + package_name + '/launch', _files('launch')),
    ],
    python_requires='>=3.11',
    install_requires=INSTALL_REQUIRES,
    extras_require={'test': TESTS_REQUIRE},
    zip_safe=False,
    maintainer='catheter_control maintainers',
    maintainer_email='maintainer@example.com',
    description='Configuration control of tendon-driven continuum catheters '
    '(Camarillo et al., IEEE T-RO 2009) for ROS 2 Jazzy.',
    license='Apache-2.0',
    entry_points={
        # the nodes and catheter_sim start in catheter_control.ros.start: a Ctrl-C while they
        # import ends them quietly
        'console_scripts': [
            'catheter_model = catheter_control.tools.model_cli:main',
            'catheter_demo = catheter_control.tools.demo:main',
            'catheter_identify = catheter_control.tools.identify_cli:main',
            'bag_recorder = catheter_control.ros.start:bag_recorder',
            'configuration_command = catheter_control.ros.start:configuration_command',
            'slack_estimator = catheter_control.ros.start:slack_estimator',
            'tendon_drive = catheter_control.ros.start:tendon_drive',
            'shape = catheter_control.ros.start:shape',
            'catheter_sim = catheter_control.ros.start:catheter_sim',
            'sim_camera = catheter_control.ros.start:sim_camera',
            'foxglove_view = catheter_control.ros.start:foxglove_view',
        ],
        # drive backends by name (docs/architecture.md section 7); hardware drivers register the
        # same way
        'catheter_control.drive_backends': [
            'sim = catheter_control.drive.sim:SimDriveBackend',
            'canopen = catheter_control.drive.canopen:CanopenDriveBackend',
            'auto = catheter_control.drive.auto:AutoDriveBackend',
        ],
    },
)
