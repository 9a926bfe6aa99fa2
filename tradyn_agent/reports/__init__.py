"""Reports over sweep outputs: the baselines-against-MPC benchmark (:mod:`.benchmark`), the
paper's planning tables from planning jobs (:mod:`.planning_tables`) and hyperparameter studies
(:mod:`.tuning`)."""
