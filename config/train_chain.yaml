# Training config for train_node: nonlinear spring-mass-damper chain (paper section III.A.1).
#   train_node --config config/train_chain.yaml            (ros2 run hsv_rom_sim train_node ...)
# Every key is optional except plant; flags (--orders, --tolerance, --output, ...) override.
description: "8-mass chain, cubic springs: 1-step order 3 is exact, so the loop stops at once"
plant: chain                      # 'chain', 'ic3x' or 'package.module:Class' (your own Plant)
plant_args: {n_masses: 8, order: 3}
# ranges: {x1: {min: -1.0, max: 1.0, unit: m}}   # override the plant's default_box(); deg, deg/s, km allowed
# ranges_file: chain_ranges.yaml                  # a YAML with a 'ranges' mapping, relative to this file
forms: [1step, 2step_exact]       # 1step (eq. 13), 2step_literal (eq. 5, xdot = A x + B u), 2step_exact
orders: [1, 2, 3]                 # complete polynomials of these orders are tried (eqs. 6-8)
basis: legendre                   # legendre (better conditioned) or monomial (the paper's)
ranks: [full]                     # retained bases r to try (truncation); 'full' keeps every one
poly_inputs: auto                 # auto: the variables that influence the rates; or a list of names
influence_tol: 1.0e-9             # a variable is dropped below this normalised influence
compression_tol: 1.0e-12          # drop coefficient columns with max |C_ij| / range_i below this
compression_scale: output         # output: tolerance relative to each output's range; none: absolute
output_scaling: range             # rows of S divided by their range before the SVD; none: raw (paper)
tolerance: 1.0e-6                 # stop when the largest test NRMSE of any state rate is <= this
n_train: 1000                     # initial training samples m (LHS)
n_test: 500                       # testing samples k (LHS, separate seed)
sample_budget: 4000               # most training samples; more are added by 'growth' each round
growth: 2.0
seed: 7
reference: auto                   # 2step_exact expansion point: auto (trim, else box centre), trim, center
trim: auto                        # stored in the model: auto (plant.trim() if the plant has one), none
quad_nodes: 4                     # Gauss-Legendre nodes for the segment-averaged Jacobians
solver: cholesky                  # cholesky (ridge-regularised normal equations) or qr (streamed)
ridge: 1.0e-12                    # ridge lambda = ridge * trace(d d^T) / T
fit_chunk: 4096                   # samples per chunk when accumulating d d^T
sample_chunk: 500                 # points per plant-evaluation chunk
executor: serial                  # serial, local (process pool) or {type: local, workers: 2}
# store: .samples                 # resumable sample chunks (relative to the working directory)
output: chain_model.npz           # relative to the working directory
max_terms: 12000
save_unconverged: false
