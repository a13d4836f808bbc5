# A stand-in for eclipse/zenoh (a Python session in router mode on 7447), built on the fcm-people
# image, which already has eclipse-zenoh.  Only for tests where Docker Hub is out of reach:
#   docker build -t eclipse/zenoh:latest --build-arg BASE=fcm-people:latest docker/zenoh-router
ARG BASE=fcm-people:latest
FROM ${BASE}
COPY router.py /opt/zenoh-router/router.py
EXPOSE 7447
HEALTHCHECK NONE
ENTRYPOINT ["python", "/opt/zenoh-router/router.py"]
CMD []
