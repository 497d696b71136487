"""Controllers: agent interface, CBF shield, LQR, pure pursuit, MCTS planner."""
