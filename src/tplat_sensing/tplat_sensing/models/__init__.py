"""Physics models of thesis chapters 3-4: RDEA (rdea), T-Platform (tplatform, kernels)."""
