"""Leaderboards (`boards`) and `compare`, which ranks a method against them."""
