# Real models, the paper setup: SAM automatic masks + open_clip ViT-B-16 / laion2b_s34b_b88k.
# Weights are never downloaded at run time: point sam.checkpoint at a local file
# (https://dl.fbaipublicfiles.com/segment_anything/sam_vit_h_4b8939.pth) and have the open_clip
# weights in the local Hugging Face cache, or set open_clip.checkpoint to a local file.
segmenter: sam
encoder: open_clip
frame_stride: 1
seed: 0
sam:
  model_type: vit_h
  checkpoint: ${oc.env:SAM_CHECKPOINT,""}
  points_per_side: 32
  pred_iou_thresh: 0.7
  stability_score_thresh: 0.85
  box_nms_thresh: 0.7
  min_mask_region_area: 100
  min_mask_px: 50
  mask_nms_iou: 0.8
open_clip:
  model: ViT-B-16
  pretrained: laion2b_s34b_b88k
  checkpoint: ${oc.env:OPEN_CLIP_CHECKPOINT,""}
  batch_size: 32
