"""The integrity harness: the stress matrix of chosen cases (``integrity``) and the Hypothesis
search over the parameters' ranges (``integrity_space``), both through ``core.session``."""
