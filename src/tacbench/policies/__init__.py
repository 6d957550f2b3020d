"""Visuotactile diffusion policies: shared encoders, four fusion architectures, one trainer.

>>> from tacbench.policies import list_policies, make_policy
>>> list_policies()
['cma', 'cp', 'early_fusion', 'transformer']
>>> policy = make_policy("cma", dataset.feature_spec, normalizer=dataset.normalizer)

Needs the ``train`` extra (torch); modules importing torch are loaded on first use.
"""

from tacbench.policies.registry import (
    PolicyEntry,
    get_policy,
    list_policies,
    make_policy,
    register_policy,
)

__all__ = ["PolicyEntry", "get_policy", "list_policies", "make_policy", "register_policy"]
