"""beyond: Object-Goal Navigation (the BEyond method) with an embedded Habitat-style simulator.

Importing the package registers the Gymnasium environments ``beyond/ObjectNav-v0`` and
``beyond/PointNav-v0``.
"""

__version__ = "0.1.0"


def _register() -> None:
    import gymnasium

    if "beyond/ObjectNav-v0" not in gymnasium.registry:
        gymnasium.register(id="beyond/ObjectNav-v0", entry_point="beyond.sim.env:ObjectNavEnv",
                           disable_env_checker=False)
    if "beyond/PointNav-v0" not in gymnasium.registry:
        gymnasium.register(id="beyond/PointNav-v0", entry_point="beyond.sim.pointnav:PointNavEnv",
                           disable_env_checker=False)


_register()
