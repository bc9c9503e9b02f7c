# The default catheter: the paper's Table I (Camarillo, Carlson, Salisbury,
# IEEE T-RO 2009), three sections and four tendons, converted to SI.
# The paper's value and unit stand beside every number. Its "K_b (N/mm^2)" is a
# bending stiffness EI in N*mm^2 (docs/architecture.md section 2): 530 N*mm^2 = 5.3e-4 N*m^2.
# Section 0 is the 700 mm shaft (a steel mandrel makes it stiff in bending);
# tendons 0, 1 terminate on section 1, tendons 2, 3 on section 2.
# Tendon lengths l_t (764 mm, 825 mm in Table I) are not parameters: they are the
# cumulative section lengths (L_t of section III-B), 0.7 + 0.064 and 0.7 + 0.064 + 0.061 m.
/**:
  ros__parameters:
    catheter:
      # l0 [m]:                     700 mm,  64 mm,  61 mm
      section_lengths: [0.7, 0.064, 0.061]
      # K_a [N]:                    8,890 N, 530 N,  530 N
      section_axial_stiffness: [8890.0, 530.0, 530.0]
      # K_b = EI [N m^2]:           1e7 N mm^2, 530 N mm^2, 530 N mm^2
      section_bending_stiffness: [10.0, 5.3e-4, 5.3e-4]
      tendon_names: [tendon_0, tendon_1, tendon_2, tendon_3]
      # section each tendon terminates on (Table I, column [d_x, d_z]_j)
      tendon_sections: [1, 1, 2, 2]
      # d_x [m]:                    1.98 mm, 0.01 mm, -1.94 mm, -0.15 mm
      tendon_locations_x: [1.98e-3, 0.01e-3, -1.94e-3, -0.15e-3]
      # d_z [m]:                    -0.21 mm, -2.00 mm, 0.48 mm, 1.99 mm
      tendon_locations_z: [-0.21e-3, -2.00e-3, 0.48e-3, 1.99e-3]
      # K_t = EA [N]:               4,450 N each
      tendon_stiffness: [4450.0, 4450.0, 4450.0, 4450.0]
      # outer radius [m]:           4.0 mm outer diameter (section IV-A)
      outer_radius: 0.002
      # identification; all zero is the paper's model exactly:
      # encoder reading of each tendon at the model's zero displacement [m] (model y = encoder y - offset)
      tendon_zero_offsets: [0.0, 0.0, 0.0, 0.0]
      # tendon length outside the catheter (drive unit, sheath) [m], added to L_t for its stretch (eq. 4)
      tendon_free_lengths: [0.0, 0.0, 0.0, 0.0]
      # distance along the tip tangent from the distal end to the tracked point (sensor, marker band) [m]
      tip_offset: 0.0
    # The Cosserat-rod plant's extra parameters (tendon_drive plant:=cosserat, catheter_model --plant
    # cosserat); not part of the paper's model. Defaults if absent: GJ = K_b / (1 + nu), nu = 0.5.
    rod:
      # GJ [N m^2]:                 K_b / 1.5 (solid round polymer section, nu = 0.5)
      section_torsional_stiffness: [6.667, 3.533e-4, 3.533e-4]
      # mass per length [kg/m]:     4 mm polymer tube, 1200 kg/m^3
      section_linear_density: [0.015, 0.015, 0.015]
      # RK4 steps per section (tip converged to < 1e-6 m on this catheter)
      steps_per_section: [24, 24, 24]
