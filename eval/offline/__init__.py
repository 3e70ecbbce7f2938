"""Offline scoring on recordings and worlds, with no robot driving: Table I across models and seeds, the action
metrics beside it, the global maps against the worlds' truth, and open-loop replay."""
