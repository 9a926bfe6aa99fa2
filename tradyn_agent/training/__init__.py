"""Learning the model: datasets from the vector env (:mod:`.data`), the resumable training loop
(:mod:`.train`) and the recipes that rebuild the shipped models (:mod:`.recipes`)."""
