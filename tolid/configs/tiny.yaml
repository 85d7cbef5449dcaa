# tiny: CPU-sized TOLiD pretraining for tests, the demo and the benchmark (minutes on a laptop CPU).
# Model: TolidConfig.tiny() - WaffleIron 4 layers x 32 (FOV +-32 m, z -4..6 m, 1 m cells; points outside
# are cropped), vitt14 student (32-d, 4 blocks), vitm14 teacher (48-d), J = 2 stages (FA with 2 heads),
# 56 x 56 input = 4 x 4 tokens, kNN k = 4.
name: tiny
model:
  preset: tiny
data:
  voxel_size: 0.1        # metres
  max_points: 2000       # voxelised points kept per sweep (nearest a random point)
  min_depth: 1.0         # metres; nearer points are not paired with the camera
  crop: tight            # tight (paper) | square | full
  min_crop: 28           # pixels, minimum crop side in the source image
  min_visible: 8         # a drawn view sees at least this many points
  num_workers: 0
augment: {enabled: true, rotate_z: true, flip_xy: true, scale: 0.1}
epochs: 5
batch_size: 2            # global, split over the processes
lr: 5.0e-4
min_lr: 1.0e-6
warmup_frac: 0.1
weight_decay: 0.03
grad_clip: 1.0
precision: auto          # bf16 autocast on a GPU, fp32 on CPU
checkpoint_every: 50
keep_checkpoints: 2
log_every: 1
seed: 0
