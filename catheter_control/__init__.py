"""catheter_control: configuration control of tendon-driven continuum catheters.

The model library (:mod:`catheter_control.model`) implements the coupled beam
configuration model of Camarillo, Carlson and Salisbury (IEEE T-RO 2009).
"""

__version__ = "0.1.0"


def _register_install_prefix():
    """Make the environment this package is installed in an ament prefix.

    ``pip install`` into a virtual environment puts the ament index marker at
    ``<sys.prefix>/share/ament_index/resource_index/packages/catheter_control``
    and the share directory at ``<sys.prefix>/share/catheter_control``, but
    nothing there sources a ``setup.bash``, so ``AMENT_PREFIX_PATH`` need not
    name ``sys.prefix``.  If the marker exists and ``sys.prefix`` is not
    already listed, prepend it, so that
    ``ament_index_python.get_package_share_directory('catheter_control')``
    works from console scripts, notebooks and tests run with the venv's Python.

    A colcon/ROS install (``source install/setup.bash``) already sets the
    variable and is left alone.  This imports nothing from ROS and never
    raises: on any problem the environment stays as it was.
    """
    try:
        import os
        import sys

        prefix = sys.prefix
        marker = os.path.join(
            prefix, 'share', 'ament_index', 'resource_index', 'packages', 'catheter_control'
        )
        if not os.path.isfile(marker):
            return
        entries = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
        real_prefix = os.path.realpath(prefix)
        if any(os.path.realpath(p) == real_prefix for p in entries):
            return
        os.environ['AMENT_PREFIX_PATH'] = os.pathsep.join([prefix] + entries)
    except Exception:  # noqa: BLE001 - an import hook must never break the import
        pass


_register_install_prefix()
del _register_install_prefix
