# impact_fenicsx in a container: Debian 13 (trixie) with python3-dolfinx 0.9 from Debian.
# The image runs exactly the steps of the local set-up: scripts/install-packages reads debian-packages.txt
# (the same list scripts/in-env installs on Debian 13 and into the cached trixie root on Debian 12), and every
# command goes through scripts/in-env, which on Debian 13 only checks the list and runs the command.
#
#   docker build -t impact-fenicsx .
#   docker run --rm -v "$PWD/runs:/opt/impact_fenicsx/runs" impact-fenicsx mpirun -n 2 python3 run.py
FROM debian:trixie
WORKDIR /opt/impact_fenicsx
COPY debian-packages.txt ./
COPY scripts/install-packages scripts/
RUN scripts/install-packages debian-packages.txt && apt-get clean && rm -rf /var/lib/apt/lists/*
COPY . .
ENTRYPOINT ["scripts/in-env"]
CMD ["mpirun", "-n", "2", "python3", "run.py"]
