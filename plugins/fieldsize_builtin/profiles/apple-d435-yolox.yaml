# Apples and oranges seen by a RealSense D435 at 0.3-1.5 m, found by a YOLOX detector trained on COCO.
# The repository ships no model: set `model` (and `class_names_file`) to your own files. A relative
# path is taken from this file's folder; ~ and $VARIABLES are expanded. The paths below are the shared
# YOLOX-Nano of the development setup (shared/data beside the repository, see its PROVENANCE.md), seen
# from this folder.
name: apple-d435-yolox
description: Apples and oranges with a RealSense D435; YOLOX (COCO) boxes, fieldsize's spheroid-cap centre and surface-corrected size.
detector:
  name: onnx-yolox
  options:
    model: ../../../../shared/data/models/yolox_nano/yolox_nano.onnx        # edit: your YOLOX .onnx file
    class_names_file: ../../../../shared/data/models/yolox_nano/coco_classes.txt  # edit: its class names, one per line
    classes: [apple, orange]
    class_agnostic_nms: true  # one fruit, one row: a box both "apple" and "orange" is kept once
    confidence_threshold: 0.25
    iou_threshold: 0.45
    providers: auto          # CUDA when onnxruntime-gpu is installed, else CPU
    threads: 0               # onnxruntime's choice
sampler:
  name: spheroid-cap         # without masks it uses the ellipse inscribed in each box
  options:
    depth_offset_mm: 4.2
sizer:
  name: surface-corrected
# Is each box a fruit at all (docs/methods.md, the depth check)? Apples and oranges are 40-120 mm across;
# what fails is flagged not_fruit, kept in detections.csv and left out of the sizes.
depth_check:
  enabled: true
  distance_mm: [150, 2500]
  size_mm: [35, 130]
recording:
  rerun: true
  jpeg_quality: 85
  depth: true
