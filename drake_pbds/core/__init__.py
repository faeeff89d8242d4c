"""The controller library: manifolds, task maps, tasks, the PBDS tree, the
inverse-dynamics QP, the two Drake LeafSystems and the builder that wires
them. It knows no scenario file and no command line."""
