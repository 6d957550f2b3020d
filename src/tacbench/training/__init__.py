"""The training core shared by the policy and the world-model trainers: checkpoint files
(:mod:`~tacbench.training.checkpoint`) and the loop (:mod:`~tacbench.training.loop`). Each
trainer keeps only its configuration, its dataset and its loss."""
