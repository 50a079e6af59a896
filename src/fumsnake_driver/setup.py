from glob import glob

from setuptools import find_packages, setup

package_name = 'fumsnake_driver'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', sorted(glob('launch/*.launch.py'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='FUM-Snake 5 developers',
    maintainer_email='fumsnake@example.org',
    description='Dynamixel RX-64 driver and mock servo bus for the FUM-Snake 5',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'driver_node = fumsnake_driver.driver_node:main',
            'mock_bus = fumsnake_driver.mock_bus_node:main',
        ],
    },
)
