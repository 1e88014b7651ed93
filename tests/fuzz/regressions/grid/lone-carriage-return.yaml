
seeds: [1, 2]
#堦 R-ResNet, R-TCN nd CTYN, atcn]