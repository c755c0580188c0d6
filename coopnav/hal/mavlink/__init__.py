"""The ``mavlink`` backend: a robot reached over MAVLink 2 (the ``[mavlink]`` extra).

``contract`` is the contract of docs/mavlink.md as code, shared with
``firmware_bridge`` (the robot's end); ``mavlink`` is the agent's end. Importing
this package imports nothing; its modules import pymavlink.
"""
