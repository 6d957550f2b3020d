"""World models and the physical-usefulness protocol (FVD, CLRS, reachability gain)."""

# The registry of world models (name -> fusion of the latent model) and the inverse-dynamics
# model; torch-free, so that the command line can list them without importing torch.
WORLD_MODELS: dict[str, str] = {"visual_only": "none", "vt_concat": "concat", "vt_crossattn": "crossattn"}
MODELS: tuple[str, ...] = (*WORLD_MODELS, "idm")
