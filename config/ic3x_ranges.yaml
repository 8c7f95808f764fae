# Sampling box of the IC3X-like plant (paper Table 3), user units: degrees and deg/s are
# converted to SI at load (Plant.box_from_ranges). IC3XPlant().default_box() is the same box.
# Deviations from Table 3 (reasons in docs/plant-model.md, "Sampling box"):
#   w     Table 3 [-40, 24] m/s  -> [221, 285]: same 64 m/s width, shifted about the trim
#         w0 = 249.2 m/s (alpha0 = 8.07 deg at 25 km); the manoeuvre spans 230.4..275.4.
#   fin*  Table 3 [0, 1] deg     -> [7.35, 8.85]: the trim deflection is 7.59 deg and the
#         manoeuvre adds +1 deg, so the width grows from 1 to 1.5 deg to keep a margin.
#   x     Table 3 [0, 5310] m    -> [0, 5400]: ground speed u/cos(alpha0) = 1774.6 m/s gives
#         x(3 s) = 5323 m. x and y enter no rate (flat Earth).
plant: ic3x
ranges:
  u:       {min: 1744.0, max: 1770.0, unit: m/s}
  v:       {min: -0.01,  max: 0.01,   unit: m/s}
  w:       {min: 221.0,  max: 285.0,  unit: m/s}
  p:       {min: -0.6,   max: 0.6,    unit: deg/s}
  q:       {min: -23.0,  max: 29.0,   unit: deg/s}
  r:       {min: -0.6,   max: 0.6,    unit: deg/s}
  x:       {min: 0.0,    max: 5400.0, unit: m}
  y:       {min: -0.1,   max: 0.1,    unit: m}
  z:       {min: -6.0,   max: 9.0,    unit: m}
  phi:     {min: -0.6,   max: 0.6,    unit: deg}
  theta:   {min: -1.2,   max: 12.0,   unit: deg}
  psi:     {min: -0.6,   max: 0.6,    unit: deg}
  eta1:    {min: -0.001, max: 0.001,  unit: "1"}
  eta2:    {min: -0.001, max: 0.001,  unit: "1"}
  eta1dot: {min: -0.1,   max: 0.1,    unit: 1/s}
  eta2dot: {min: -0.1,   max: 0.1,    unit: 1/s}
  fin1:    {min: 7.35,   max: 8.85,   unit: deg}
  fin2:    {min: 7.35,   max: 8.85,   unit: deg}
  fin3:    {min: 7.35,   max: 8.85,   unit: deg}
  fin4:    {min: 7.35,   max: 8.85,   unit: deg}
