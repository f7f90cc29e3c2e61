from setuptools import find_packages, setup

package_name = 'triflex_core'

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
    description='The ROS-free core of triflex: laws, frames, world, stepping, metrics, studies.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [],
    },
)
