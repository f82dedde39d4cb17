# Apples and oranges in plain photos (no depth) with a tennis ball in view as the scale: each fruit is put
# at the distance of the ball nearest it in the image (Z = f * 65.46 mm / the ball's pixel diameter) and
# sized from its box there, so its size is the ball's 65.46 mm times the ratio of their pixel diameters (the
# camera's focal length all but cancels out). On orchard photos with tennis balls that hand ratio gave apple
# diameters within 3.7 mm RMSE of calipers. It assumes fruit and ball at one distance from the camera: a
# fruit 10% nearer than the ball comes out 10% too large. Hang or lay a ball beside the fruit you size,
# or put three or more in view and set `ranging: plane` (fruit on the plane through the balls' centres).
# The balls are detected as COCO "sports ball", flagged `reference` and never counted as fruit; fruit in
# a photo without a ball are flagged `no_reference` and not sized.
# The repository ships no model: set `model` (and `class_names_file`) to your own files (a relative path is
# taken from this file's folder; ~ and $VARIABLES are expanded). The paths below are the shared YOLOX-Nano
# (Apache-2.0) of the development setup (shared/data beside the repository, see its PROVENANCE.md), seen
# from this folder.
name: fruit-photo-reference
description: Apples and oranges in RGB photos with a tennis ball as the scale; YOLOX (COCO) boxes, ranged by the nearest ball (reference sampler), size from the box's angles at that distance, a fruit per detection.
detector:
  name: onnx-yolox
  options:
    model: ../../../../shared/data/models/yolox_nano/yolox_nano.onnx        # edit: your YOLOX .onnx file
    class_names_file: ../../../../shared/data/models/yolox_nano/coco_classes.txt  # edit: its class names, one per line
    classes: [apple, orange, sports ball]   # the fruit, and the reference
    confidence_threshold: 0.25
    iou_threshold: 0.45
    tiles: auto              # phone photos of 12 MP: fruit and ball are small at 416 px
    providers: auto
    threads: 0
sampler:
  name: reference
  options:
    class_name: sports ball  # detections of this class are the references
    diameter_mm: 65.46       # a tennis ball (ITF: 65.4-68.6 mm); 26.15 for a Turkish 1 lira coin (shape: disc)
    shape: sphere
    ranging: nearest         # nearest | plane (>= 3 references: fruit on the plane through their centres)
    edge_px: 1.0             # 1-sigma error of the ball's pixel diameter
    distance_spread: 0.05    # stated assumption: fruit within 5% (1 sigma) of their ball's distance
    resting: false           # true: fruit and balls lie on one surface (fruit centred their radius off it)
# surface-corrected sizes from the box's angles at the centre's distance the sampler gives: on rendered
# photos (tests/test_reference_sampler.py) 0.26 mm RMSE against 1.2 mm for bbox-thin-lens, whose
# w = z * w_px / fx grows 1-5% for fruit 10-25 degrees off the image centre.
sizer:
  name: surface-corrected
tracker:
  name: none                 # photos of different trees: each detection is its own fruit in fruits.csv
fusion:
  min_sightings: 1           # one photo sizes a fruit
recording:
  rerun: false
  jpeg_quality: 85
  depth: false
# Apples are lighter than water (0.76-0.88 g/cm^3): M = 0.8 (pi/6) H W^2 = 0.42 H W^2 (g, cm).
mass:
  k: 0.42
  length: height
