"""The robot's contract: what every robot implements and its ground stations rely on.

A real robot's firmware implements this, and the dialect (``protocol/balancebot.xml``),
alone; the simulator (``sim_robot``) implements it too, and the ground station and the
analysis read it from here.

- :mod:`protocol.robot.params`: the parameter declaration (names, units, ranges,
  descriptions, defaults, the checks between parameters), and which parameters wait
  for a restart.
- :mod:`protocol.robot.modes`: the modes that drive the motors, and how BALANCE_MODE
  travels in HEARTBEAT for standard clients.
- :mod:`protocol.robot.filter`: the tilt filter's parameters, defaults and boot state.

Simulator extensions, not part of the contract (a real robot answers the commands
MAV_RESULT_UNSUPPORTED and never sends the message):

- MAV_CMD_BALANCE_PUSH (push the body) and MAV_CMD_BALANCE_RESET (stand a fallen robot
  up again, as a person's hands do);
- BALANCE_TRUTH (the plant's true state) and its rate TEL_TRUTH_HZ;
- the simulator's parameters (``SIM_`` plant and sensors, MOT_MODEL's ideal actuators):
  :mod:`sim_robot.params` declares them as an extension of the contract's table.
"""
