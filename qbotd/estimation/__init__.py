"""Estimation: pure filters that turn observations (own and peers') into a target estimate."""
