"""``python -m fcn_gnn.sample [overrides]`` (:mod:`fcn_gnn.sample.cli`)."""

from fcn_gnn.sample.cli import main

main()
