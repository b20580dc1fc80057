"""Which third-party readers open a vtcsuite frame, and do they read the same numbers?

    OPENCV_IO_ENABLE_OPENEXR=1 python tools/check_exr_readers.py DATASET [--site DIR]

``DIR``: a folder holding OpenImageIO and/or OpenCV (``pip install --target DIR openimageio
"opencv-python-headless<5"``); neither is a vtcsuite dependency. For the first frame of
``DATASET``: the channels OpenImageIO lists, whether each equals vtcsuite's reading bit for bit,
which channel it takes as depth; what ``cv2.imread(..., IMREAD_UNCHANGED)`` returns and which
channel(s) it equals. docs/datasets.md quotes the result.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("dataset")
    p.add_argument("--site", help="folder with openimageio / opencv-python-headless installed")
    a = p.parse_args(argv)
    if a.site:
        sys.path.insert(0, a.site)
    os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")
    import numpy as np

    from vtcsuite.datasets import read_exr

    frame = sorted(Path(a.dataset).glob("frames/**/*.exr"))[0]
    print(f"frame: {frame}")
    try:
        import OpenImageIO as oiio
    except ImportError:
        print("OpenImageIO: not installed")
    else:
        inp = oiio.ImageInput.open(str(frame))
        spec = inp.spec()
        names = list(spec.channelnames)
        px = inp.read_image(0, 0, 0, spec.nchannels, "float")
        inp.close()
        ours = read_exr(frame, channels=tuple(names))[0]
        same = [n for i, n in enumerate(names) if np.array_equal(px[..., i], ours[n])]
        depth = names[spec.z_channel] if spec.z_channel >= 0 else None
        print(f"OpenImageIO {oiio.__version__}: channels {names}; bit-identical: {same}; depth channel: {depth}")
    try:
        import cv2
    except ImportError:
        print("OpenCV: not installed")
    else:
        img = cv2.imread(str(frame), cv2.IMREAD_UNCHANGED)
        if img is None:
            print(f"OpenCV {cv2.__version__}: cannot read the file (imread returned None)")
        else:
            ours, _ = read_exr(frame, channels=("Y",))[0], None
            planes = [img] if img.ndim == 2 else [img[..., k] for k in range(img.shape[2])]
            print(f"OpenCV {cv2.__version__}: shape {img.shape}; plane 0 equals Y: {np.array_equal(planes[0], ours)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
