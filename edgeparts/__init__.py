"""edgeparts: learn predictive object parts from grasp exploration and transfer grasps."""
