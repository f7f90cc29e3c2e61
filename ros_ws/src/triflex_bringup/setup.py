from glob import glob

from setuptools import find_packages, setup

package_name = 'triflex_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', sorted(glob('launch/*.launch.py'))),
        ('share/' + package_name + '/scenarios', sorted(glob('scenarios/*.yaml'))),
        ('share/' + package_name + '/config', sorted(glob('config/*'))),
    ],
    install_requires=['setuptools'],
    tests_require=['pytest'],
    extras_require={'test': ['pytest']},
    zip_safe=True,
    maintainer='triflex developers',
    maintainer_email='triflex@example.com',
    description='Launch files, scenarios, configs and the user commands of triflex.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'run = triflex_bringup.run:main',
            'node = triflex_bringup.node:main',
            'replay = triflex_bringup.replay:main',
            'view = triflex_bringup.view:main',
            'check = triflex_bringup.check:main',
            'certs = triflex_bringup.certs:main',
            'plot = triflex_sim.viz.plotting:main',
            'formation = triflex_bringup.one_process:main',
        ],
    },
)
