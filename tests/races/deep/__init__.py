"""Bugs that need several holds, among busy tasks that share nothing with them."""
