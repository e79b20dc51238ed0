"""Robotic manipulation on the gtsam-fnlp core: Panda arms, boxes, and their constraint factors."""
