"""Two-way coupling of SAPIEN hand articulations with the MPM solver (see README.md here).

    from crosshand.sim.coupling.link_colliders import link_colliders      # hand -> collider shapes per link
    from crosshand.sim.coupling.two_way import HandMPMCoupling            # the staggered physics step
    from crosshand.sim.coupling.config import CouplingConfig

Importing this package imports nothing heavy.
"""
