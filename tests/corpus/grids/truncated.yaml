name: cut
base:
  model: { name: r_tcn, preset: ti