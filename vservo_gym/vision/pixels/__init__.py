"""Camera images of the features and the paper's colour-threshold front-end (Sec. VI-B).

* :mod:`~vservo_gym.vision.pixels.render` -- coloured discs in exact perspective with sensor
  effects: :func:`render` (one view at the camera's resolution), :func:`render_batch` and
  :func:`render_small` (small views for learning, fast);
* :mod:`~vservo_gym.vision.pixels.frontend` -- :func:`extract` (colour thresholding, blobs,
  sub-pixel centroids, visibility);
* :mod:`~vservo_gym.vision.pixels.tracker` -- :class:`LKTracker` (pyramidal Lucas-Kanade
  seeded by the detections).

Colours are RGB throughout.  Imports only numpy, scipy, OpenCV, numba and ``vservo_gym.vision``.
(The function :func:`render` shadows its module as an attribute of this package: import the
module as ``from vservo_gym.vision.pixels.render import ...``.)
"""
from vservo_gym.vision.pixels.frontend import FrontendOptions, check_colours, extract
from vservo_gym.vision.pixels.render import (DEFAULT_COLOURS, ImageOptions, disc_ellipses, facing_normals, feature_colours,
                                             image_motion, render, render_batch, render_small, scaled_camera)
from vservo_gym.vision.pixels.tracker import LKTracker

__all__ = ["DEFAULT_COLOURS", "ImageOptions", "FrontendOptions", "LKTracker", "check_colours", "disc_ellipses", "extract",
           "facing_normals",
           "feature_colours", "image_motion", "render", "render_batch", "render_small", "scaled_camera"]
