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


def _files(directory):
    """Return the regular files directly inside ``directory`` (sorted)."""
    return sorted(p for p in glob(os.path.join(directory, '*')) if os.path.isfile(p))


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages',
            ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', _files('config')),
        ('share/' + package_name + '/launch', _files('launch')),
    ],
    python_requires='>=3.11',
    install_requires=[
        'numpy>=1.24',
        'scipy>=1.10',
        'osqp>=1.0',
        'pyyaml>=6.0',
        'numba>=0.60',
    ],
    zip_safe=False,
    maintainer='catheter_control maintainers',
    maintainer_email='maintainer@example.com',
    description='Configuration control of tendon-driven continuum catheters '
                '(Camarillo et al., IEEE T-RO 2009) for ROS 2 Jazzy.',
    license='Apache-2.0',
    entry_points={
        # the nodes and catheter_sim start in catheter_control.ros.start: a Ctrl-C while they import ends them quietly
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
        # drive backends by name (architecture.md section 7); hardware drivers register the same way
        'catheter_control.drive_backends': [
            'sim = catheter_control.drive.sim:SimDriveBackend',
            'canopen = catheter_control.drive.canopen:CanopenDriveBackend',
            'auto = catheter_control.drive.auto:AutoDriveBackend',
        ],
    },
)
