"""otpipe: reward-free offline RL by optimal-transport reward labelling."""

__version__ = "0.1.0"
