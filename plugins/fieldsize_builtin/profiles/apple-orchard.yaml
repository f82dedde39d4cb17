# Red apples on the tree, seen by an RGB-D camera (RealSense D435/D455, Azure Kinect) at 1-2 m from the row.
# The detector was chosen by measurement (docs/benchmarks/detection.md, detection-mosaic.md): on the 7
# labelled real apple photos YOLOX-Nano (COCO) finds 28-29 of 38 apples at precision 0.78-0.83 where the
# colour detector finds 6 at 0.21; on a 1920x1080 frame of those apples at native size (10-60 px) tiles
# raise YOLOX's recall from 0.03 to 0.69 at precision 0.93. Tiles cost time (12x the untiled pass there,
# 0.63 s a frame on a busy 2-core CPU); set `tiles: off` for 640x480 frames.
# The repository ships no model: set `model` (and `class_names_file`) to your own files. A relative path is
# taken from this file's folder; ~ and $VARIABLES are expanded. The paths below are the shared YOLOX-Nano of
# the development setup (shared/data beside the repository, see its PROVENANCE.md), seen from this folder.
name: apple-orchard
description: Red apples on the tree with an RGB-D camera at 1-2 m; YOLOX (COCO) boxes with tiles, the depth check, spheroid-cap centre and surface-corrected size.
detector:
  name: onnx-yolox
  options:
    model: ../../../../shared/data/models/yolox_nano/yolox_nano.onnx        # edit: your YOLOX .onnx file
    class_names_file: ../../../../shared/data/models/yolox_nano/coco_classes.txt  # edit: its class names, one per line
    classes: [apple]
    confidence_threshold: 0.25
    iou_threshold: 0.45
    tiles: auto              # apples of 20-60 px in a 1280x720 or 1920x1080 frame are too small at 416 px
    providers: auto
    threads: 0
sampler:
  name: spheroid-cap         # without masks it uses the ellipse inscribed in each box
  options:
    depth_offset_mm: 4.2     # the D435's depth origin to front glass; 0 for an Azure Kinect
sizer:
  name: surface-corrected
tracker:
  name: iou-3d
# Apples hang in front of leaves and wood: a box whose outline does not step back to what lies behind it,
# or whose surface does not bulge, is not an apple (a red sign, a reflector, a painted post). Apples grown
# for sale are 50-100 mm across; 40-120 mm leaves room for small and very large fruit.
depth_check:
  enabled: true
  distance_mm: [300, 3000]
  size_mm: [40, 120]
recording:
  rerun: true
  jpeg_quality: 85
  depth: true
# Apples are lighter than water (0.76-0.88 g/cm^3): M = 0.8 (pi/6) H W^2 = 0.42 H W^2 (g, cm).
mass:
  k: 0.42
  length: height
# Size classes for `fieldsize export`, by diameter (the greatest diameter of the equatorial section) in
# 5 mm bands as apples are packed. Regulation (EU) No 543/2011 (Annex I Part B, part 1) sets the minimum
# diameter at 60/55/50 mm (Extra/I/II) for large-fruited varieties and 50/45/45 mm for the others.
grades:
  diameter-5mm:
    axis: width
    description: Apples by diameter in 5 mm bands (undersize below 55 mm, Class I of a large-fruited variety)
    classes:
      - {name: undersize, max_mm: 55}
      - {name: 55-60, max_mm: 60}
      - {name: 60-65, max_mm: 65}
      - {name: 65-70, max_mm: 70}
      - {name: 70-75, max_mm: 75}
      - {name: 75-80, max_mm: 80}
      - {name: 80-85, max_mm: 85}
      - {name: 85-90, max_mm: 90}
      - {name: 90+}
