"""Scripted experts that make demonstrations offline (privileged simulator state).

An expert is built as `Expert(env, rng)` on an affordflow env, `reset()` after every
`env.reset`, then `act(obs) -> action` once per step. `EXPERTS` maps env names to
(expert import path, steps to record at most, steps to keep recording after success).
"""

EXPERTS = {
    "lift": ("affordflow.envs.experts.lift:LiftExpert", 200, 10),
    "kitchen": ("affordflow.envs.experts.kitchen:KitchenExpert", 600, 0),
    "transport": ("affordflow.envs.experts.transport:TransportExpert", 800, 10),
}
