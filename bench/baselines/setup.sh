#!/bin/sh
# Create bench/baselines/.venv: the HOG+SVM baseline's own environment.
#
# OpenCV's HOG people detector (cv2.HOGDescriptor_getDefaultPeopleDetector) exists only in
# OpenCV 4.x; the service runs on OpenCV 5, which moved it to contrib.  This virtual environment
# holds opencv-python-headless<5 and numpy, nothing else, so the service's own environment keeps
# OpenCV 5.  bench/compare_detectors.py runs bench/baselines/hog_people.py with it as a subprocess.
#
#     bench/baselines/setup.sh [PYTHON]        (default: python3; needs the venv module)
set -eu
here=$(cd "$(dirname "$0")" && pwd)
python=${1:-python3}
"$python" -m venv "$here/.venv"
"$here/.venv/bin/python" -m pip install --quiet --upgrade pip
"$here/.venv/bin/python" -m pip install --quiet "opencv-python-headless<5" "numpy"
"$here/.venv/bin/python" -c "import cv2; cv2.HOGDescriptor_getDefaultPeopleDetector(); print('HOG baseline ready: OpenCV', cv2.__version__)"
