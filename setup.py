"""Install PAVER as the ``projects.paver`` namespace portion.

``projects`` has no ``__init__.py`` so that other OpenMMLab plugins
installed as ``projects.*`` (mmdet3d ships several) coexist with this one.
"""
from setuptools import find_namespace_packages, setup

setup(
    name='paver',
    version='0.1.0',
    description='PAVER: Planning-Aligned BEV Encoder Pretraining for '
    'VAD-style end-to-end driving models (OpenMMLab plugin)',
    packages=find_namespace_packages(
        include=['projects.paver', 'projects.paver.*']),
    python_requires='>=3.9',
    # The pinned stack is installed by tools/setup_env.sh (mmcv must be built
    # from source with its ops); these are the import-level requirements.
    install_requires=['numpy', 'numba', 'tqdm'],
    license='Apache-2.0',
)
