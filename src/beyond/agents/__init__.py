"""Habitat-style agents: ``reset()`` before each episode, ``act(observations) -> {"action": id}``."""
