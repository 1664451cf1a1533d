"""Neural-network building blocks: timestep embeddings, noise/velocity networks
(ConditionalUnet1D, transformer) and observation encoders (low-dim, ResNet image)."""
