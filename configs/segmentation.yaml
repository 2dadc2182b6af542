# Training the segmentation network (beyond train-seg); every key of TrainSegConfig.
# Data: beyond seg-data --split train --frames 30000 --frames-per-scene 50 --scale 4 --workers 2 --out data/seg/train
#       beyond seg-data --split val --frames 600 --frames-per-scene 30 --out data/seg/val
train_data: data/seg/train
val_data: data/seg/val
steps: 10000
batch_size: 16
lr: 0.003
weight_decay: 0.0001
warmup_steps: 300
class_weight_power: 0.3
max_class_weight: 5.0
flip: true
eval_every: 1000
checkpoint_every: 200
val_frames: 300
max_train_frames: 0
threshold: 0.55
seed: 0
far_weight: 1.0     # loss weight of goal-category pixels at z-depth >= far_depth m (times their class weight)
far_depth: 3.0
init_weights: ""  # a weights file to start from (fine-tuning); empty = random init
model:
  in_channels: 4
  widths: [24, 48, 96, 128]
  decoder_widths: [64, 32]
  num_classes: 22
  input_scale: 4
