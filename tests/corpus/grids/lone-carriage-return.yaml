name: cr
base:  model: { name: r_tcn }
