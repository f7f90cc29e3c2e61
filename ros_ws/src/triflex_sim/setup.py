from glob import glob

from setuptools import find_packages, setup

package_name = 'triflex_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/scenarios', sorted(glob('scenarios/*.yaml'))),
        ('share/' + package_name + '/config', ['config/triflex.rviz',
                                               'config/triflex.foxglove.json']),
    ],
    install_requires=['setuptools'],
    tests_require=['pytest'],
    extras_require={'test': ['pytest']},
    zip_safe=True,
    maintainer='triflex developers',
    maintainer_email='triflex@example.com',
    description='Simulator and monitor for the triflex formation.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'simulator = triflex_sim.sim_node:main',
            'monitor = triflex_sim.monitor_node:main',
            'recorder = triflex_sim.recorder_node:main',
            'markers = triflex_sim.markers_node:main',
            'live = triflex_sim.live_node:main',
        ],
    },
)
