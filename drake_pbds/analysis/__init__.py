"""The analysis layer: figures of merit of a run, the reference DS, plots,
the Meshcat drawing and the graphs of a diagram and a tree. It reads what
the scenario layer builds and runs; it drives no hardware."""
