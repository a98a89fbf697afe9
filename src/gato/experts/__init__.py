"""RL experts trained here for the domains no offline expert exists for (Atari, MuJoCo, DM Control; appendix F).

``gato experts train TASK`` (:func:`gato.experts.train.train_expert`) trains one with stable-baselines3 on a
wall-clock budget; kept experts (:mod:`gato.experts.policy`) ship in ``gato/assets/experts`` and become the
``make_expert`` of their registry task, so ``gato collect`` uses them like any other expert.
"""
