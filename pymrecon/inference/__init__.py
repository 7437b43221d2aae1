"""The inverse problem as plain data and functions: the gene space (genes.py), the problem
that evaluates gene vectors (problem.py) into evaluation records (evaluation.py),
placement, the diagnosis of bounds without physical impacts, and the result."""
