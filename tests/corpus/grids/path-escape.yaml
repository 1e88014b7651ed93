name: ../../outside
base:
  model: { name: r_tcn }
