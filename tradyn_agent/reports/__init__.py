"""Reports over sweep outputs: the baselines-against-MPC benchmark (:mod:`.benchmark`) and
hyperparameter studies (:mod:`.tuning`)."""
