# Training config of the shipped envelope model hsv_rom_sim/models/ic3x_envelope.npz (issue 18).
# Rebuild it from the repository root (single process, ~1-2 min on 2 cores):
#   train --config config/train_ic3x_envelope.yaml        (or train_node --config ...)
# The form (rom/envelope/): exact rigid-body, modal, gravity, thrust and atmosphere physics; learned
# are the 8 aerodynamic loads as coefficients in the aeroballistic frame of 15 flow variables
# (V, alpha_t, phi_a, p, q, r, h, eta, eta', fin mixes), mirror parity, Legendre total degree 4
# with alpha_t and phi_a at half weight, exact at trim (KKT), compressed with refit.
description: "IC3X envelope model: envelope form over config/ic3x_envelope.yaml"
plant: ic3x
plant_args:
  # 96 clock-angle body panels (level-3 counts otherwise): the default 32 give the yaw moment a
  # curvature kink inside +-3 deg of sideslip that no smooth polynomial follows (docs/envelope-model.md, section 2)
  mesh: {n_circ: 96, n_nose: 4, n_fore: 6, n_cyl: 4, n_fin_chord: 3, n_fin_span: 3}
forms: [envelope]
envelope_file: ic3x_envelope.yaml   # relative to this file
envelope_fit:
  order: 4                          # total degree, counted with the weights below
  # alpha_t and phi_a up to degree 8: the plant's d2M/dalpha2 changes ~10x between 3.5 and 1.5
  # deg below trim (docs/envelope-model.md section 2); at degree 4 in alpha_t the pitching moment
  # there was 15-18 N m off, which drifted the pitch doublets (issue 18)
  degree_weights: {alpha_t: 0.5, phi_a: 0.5}
  n_dense: 10000                    # extra points in the quarter box about trim ...
  dense_shrink: 0.25
  dense_weight: 3.0                 # ... weighted 3
  auto_samples: 20000               # rigid-envelope points for the bending bounds
compression_tol: 1.0e-4             # drop terms below 1e-4 of a unit-std output (then refit)
tolerance: 1.0e-3                   # largest held-out NRMSE of the 16 state rates
n_train: 20000                      # envelope LHS points (values only)
n_test: 5000                        # held-out LHS points over the whole envelope
seed: 11
trim: plant
ridge: 1.0e-12
output: hsv_rom_sim/models/ic3x_envelope.npz
