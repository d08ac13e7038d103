"""Scenarios and single experiments: configuration, initial configuration, runs, contact episodes, diagnosis, the paper's study."""
