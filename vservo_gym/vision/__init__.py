"""The paper's vision math: the camera and frames (:mod:`~vservo_gym.vision.camera`), the
planar two-view motion estimator (:mod:`~vservo_gym.vision.estimation`), its Cramer-Rao
bound (:mod:`~vservo_gym.vision.crlb`) and OpenCV's estimators for comparison
(:mod:`~vservo_gym.vision.estimators_cv`).  Imports nothing from the other layers."""
