# paper: the TOLiD pretraining of the paper (Implementation Details), for GPUs under torchrun.
# Model: TolidConfig.paper() - WaffleIron WI-48-768 (FOV +-64 m, z +-8 m, 0.5 m cells), DINOv2 ViT-B/14
# student, ViT-L/14 teacher, J = 3 stages (Frustum Attention before blocks 4 and 8 - every 4th ViT layer -
# with 12 heads), images cropped to the points' 2D support and resized to 518 x 518 (37 x 37 tokens).
# Pass the DINOv2 weights with --student dinov2_vitb14_pretrain.pth --teacher dinov2_vitl14_pretrain.pth.
name: paper
model:
  preset: paper
  wi_layer_norm: true          # LayerNorm in every layer, as ScaLR's WI-48-768 (layernorm: True)
  wi_layer_scale_init: null    # official WaffleIron LayerScale: depthwise Conv1d default init, U(-1, 1)
data:
  voxel_size: 0.1
  max_points: 20000
  min_depth: 1.0
  crop: tight
  min_crop: 28
  min_visible: 8
  num_workers: 8
augment: {enabled: true, rotate_z: true, flip_xy: true, scale: 0.1}
epochs: 25
batch_size: 16           # total over all GPUs (8 x H100 in the paper: 2 per GPU)
lr: 5.0e-4
min_lr: 1.0e-6
warmup_frac: 0.1
weight_decay: 0.03
grad_clip: 1.0
precision: auto
sync_bn: true
checkpoint_every: 2000
keep_checkpoints: 3
log_every: 20
seed: 0
