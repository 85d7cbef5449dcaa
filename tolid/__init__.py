"""TOLiD: LiDAR pretraining by distillation from a vision foundation model."""
