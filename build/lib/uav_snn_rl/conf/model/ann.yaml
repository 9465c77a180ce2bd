# ANN baseline: the same layers, init and heads with ReLU activations
name: ann
