"""`swarm sweep`: many randomized lockstep runs (feasible random starts, an in-process engine bit-identical
to `swarm run`, worker processes or a Dask cluster), one table, its figures."""
