"""affordflow: affordance-based robot manipulation with flow matching."""

__version__ = "0.1.0"
