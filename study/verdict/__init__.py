"""The verdict on a returned point: validation with plain numpy geometry, the force replay that
decides "faithful", and the failure causes of a run."""
