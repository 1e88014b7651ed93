name: typo
base:
  modle: { name: r_tcn }
