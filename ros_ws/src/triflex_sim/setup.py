from setuptools import find_packages, setup

package_name = 'triflex_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    tests_require=['pytest'],
    extras_require={'test': ['pytest']},
    zip_safe=True,
    maintainer='triflex developers',
    maintainer_email='triflex@example.com',
    description='The triflex simulator, monitor, recorder, markers and live nodes; bags; plots.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'simulator = triflex_sim.nodes.sim_node:main',
            'monitor = triflex_sim.nodes.monitor_node:main',
            'recorder = triflex_sim.nodes.recorder_node:main',
            'markers = triflex_sim.nodes.markers_node:main',
            'live = triflex_sim.nodes.live_node:main',
        ],
    },
)
