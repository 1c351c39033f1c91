"""The seed's other learners, reproduced: learned stability scores (stability_net), SAC and DDPG placing
at (i, j) (policy_gradient), the hierarchical macro / micro agent (hierarchical) and behavioural
cloning (cloning). Each trains on training.seeds' training episodes through training.env's
PositionEnv or the engine directly, logs a CSV and a learning-curve PNG under runs/, and is served as
a `Policy` for training.evaluate (compare.py runs the README's table)."""
