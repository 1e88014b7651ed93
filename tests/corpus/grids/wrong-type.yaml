name: types
base:
  train: { epochs: many }
