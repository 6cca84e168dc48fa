"""Reports: Table II beside the paper, the paper's figures, pose overlays, contact sheets."""
