"""The learners: networks, episode records, the exploration aid, DQN, PPO, Q-learning, the
random policy, the Learner contract and the registry of methods. Imports ``gridnav.world``."""
