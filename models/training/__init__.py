"""Training a Res-CNN, one module per job: the recipe (:mod:`~models.training.config`), the loss,
the data a run reads, how its network starts, the loop, and the run's files.

Import the module you need (``from models.training.loop import train``): this package imports
nothing itself, so reading a recipe (``models.training.config``) never loads torch.
"""
