"""The offline simulator: the closed loop in one process, its realism, the randomised campaign."""
