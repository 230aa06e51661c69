"""ament_python build of decel_drag_ros (also installable with plain pip)."""
from glob import glob

from setuptools import Extension, find_packages, setup

PACKAGE = 'decel_drag_ros'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (f'share/{PACKAGE}/config', sorted(glob('config/*.yaml'))),
        (f'share/{PACKAGE}/launch', sorted(glob('launch/*.launch.py'))),
        (f'share/{PACKAGE}/layouts', sorted(glob('layouts/*.json') + glob('layouts/*.xml'))),
    ],
    # the forecast's step loop in C; optional: without a compiler the package installs and
    # physics/forecast.py runs the same steps in Python (no FMA contraction: Python's bits)
    ext_modules=[Extension(f'{PACKAGE}.physics._dopri', [f'{PACKAGE}/physics/_dopri.c'],
                           optional=True,
                           extra_compile_args=['-O2', '-ffp-contract=off'])],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='decel_drag_ros maintainers',
    maintainer_email='decel-drag@example.com',
    description='Real-time decelerating-parachute drag and riser-load prediction for ROS 2',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'decel-drag = decel_drag_ros.commands.cli:main',
            'decel-drag-node = decel_drag_ros.ros.node:main',
        ],
    },
)
