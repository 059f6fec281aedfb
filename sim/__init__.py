"""PyBullet objects, hand and grasp quality (``edgeparts.sim``); built in the simulation issue."""
