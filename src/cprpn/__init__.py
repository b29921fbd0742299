"""cprpn: learned corridor prediction (CP-RPN) + in-region planning for mobile robots."""
__version__ = "0.1.0"
