"""Drivers: one robot interface and one camera interface (base.py), for the simulator and the hardware.

    sim_backend.py       SimRobot (the project's env, one control step per command), SimCamera (rendered depth)
    sim_render.py        depth images of a simulator scene with the sensor's errors
    xarm.py              UFACTORY xArm (xarm-python-sdk)
    ability_hand.py      PSYONIC Ability Hand over pyserial; ability_protocol.py: its serial protocol
    xhand.py             Robotera XHand (vendor SDK xhand_controller)
    realsense.py         Intel RealSense depth (pyrealsense2)

Vendor SDKs are optional extras, imported by each driver's connect(), never at module load.
"""
