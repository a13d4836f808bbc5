"""The detection core: the paper's pipeline as pure numpy functions, one module per stage."""
