"""Datamodules: each reads one dataset format and yields policy or affordance batches."""
