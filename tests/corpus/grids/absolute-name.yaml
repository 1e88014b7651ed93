name: /tmp/outside
base:
  model: { name: r_tcn }
