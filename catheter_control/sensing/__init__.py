"""Shape sensing: labelled point cloud -> backbone curve -> per-section arcs -> measured q.

Pure numpy/scipy; no ROS import. Typical use::

    from catheter_control.model import BeamConfigurationModel, default_parameters
    from catheter_control.sensing import fit_shape

    params = default_parameters()
    fit = fit_shape(xyz, marker, section_lengths=[s.length for s in params.sections],
                    outer_radius=params.outer_radius)
    fit.configuration        # measured q, NaN where not observable
    fit.sections[-1].bend_plane, fit.tip_position, fit.points, fit.frames
"""

from .fit import (
    FIT_DEFAULTS,
    FIT_SCHEMA,
    SectionArc,
    ShapeFit,
    ShapeFitError,
    fit_defaults,
    fit_shape,
    polyline_position,
)

__all__ = [
    "FIT_DEFAULTS",
    "FIT_SCHEMA",
    "SectionArc",
    "ShapeFit",
    "ShapeFitError",
    "fit_defaults",
    "fit_shape",
    "polyline_position",
]
