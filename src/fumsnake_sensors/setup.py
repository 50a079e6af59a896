from glob import glob

from setuptools import find_packages, setup

package_name = 'fumsnake_sensors'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'tests']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', sorted(glob('launch/*.launch.py'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='FUM-Snake 5 developers',
    maintainer_email='fumsnake@example.org',
    description='FUM-Snake 5 link boards and head camera',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'link_sensors_node = fumsnake_sensors.link_sensors_node:main',
            'camera_node = fumsnake_sensors.camera_node:main',
            'mock_link_boards = fumsnake_sensors.mock_link_boards_node:main',
            'mock_camera = fumsnake_sensors.mock_camera_node:main',
        ],
    },
)
