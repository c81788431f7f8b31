"""rclip-bench: which frozen vision-language encoder gives the best robot policies?

Data flow (one subpackage per stage)::

    envs (FrankaKitchen pixels + object masks)  ->  experts / data (scripted demos, Minari datasets)
      -> encoders (frozen CLIP / Alpha-CLIP / Robotic-CLIP features)
      -> baselines (LIV representation + reward, language-conditioned BC)
      -> eval (rollouts, success statistics, tables in results/)
"""

__version__ = "0.1.0"
