"""Pieces shared by the algorithms: the φ replay buffer, the policy encoders, task handling, callbacks."""
