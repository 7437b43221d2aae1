"""Search algorithms as ask/tell objects with state_dict()/load_state_dict(): the genetic
algorithm on DEAP (ga.py) and the CMA-ES refinement (cmaes.py)."""
