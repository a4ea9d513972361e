"""The robosuite side of dp_lab: making environments (``envs``) and scripted experts (``experts``).

Nothing here is imported by ``import dp_lab``; robosuite and MuJoCo load only when you make an env.
"""
