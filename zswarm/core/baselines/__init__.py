"""Published baselines beside the paper's strategy, each a plug-in (docs/strategy.md, "Baselines")."""
