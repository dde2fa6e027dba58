"""The origami gripper of three side-held bending OCMs (paper Fig. 8A): finger model, grasp, plots."""
