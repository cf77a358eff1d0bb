"""Real robots: perception, drivers (vendor SDKs as optional extras), safety, deployment. Writes the crosshand.core.io schema.

    crosshand.real.perception   multi-view depth -> object particles; hand meshes -> hand particles; rig calibration
    crosshand.real.recorder     a capture -> h5 episodes of domain `real`
    crosshand.real.drivers      one robot and one camera interface: simulator, xArm, Ability Hand, XHand, RealSense
    crosshand.real.safety       joint / velocity / step limits, wrist workspace box, watchdog, Ctrl-C, dry run
    crosshand.real.deploy       perceive -> plan -> safety -> execute -> record (`crosshand deploy`)

Importing any of these imports no vendor SDK (each driver imports its SDK when it connects).
"""
