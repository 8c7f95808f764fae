# Sampling of the spring-mass-damper chain (paper section III.A.1). SI units; deg allowed per range.
plant: chain                      # or package.module:Class
plant_args: {n_masses: 8, order: 4}
ranges:                           # overrides of the plant's default box (x: +-1.5 m, v: +-2 m/s, F: +-1 N)
  x8: {min: -1.2, max: 1.2}
samples: 8192
seed: 7
kind: rates                       # rates (1-step, eq. 13) | jacobians (2-step, eq. 5)
chunk_size: 1024
executor: {type: local, workers: 0}   # 0 = all cores
store: samples/chain_8x4
test_fraction: 0.2
