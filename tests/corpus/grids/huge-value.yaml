name: huge
base:
  train: { epochs: 1e400 }
