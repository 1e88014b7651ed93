name: tabs
base:
	model: { name: r_tcn }
