"""World models and the physical-usefulness protocol (FVD, CLRS, reachability gain)."""
