name: dup
base:
  model: { name: r_tcn }
  model: { name: ctin }
