from glob import glob

from setuptools import find_packages, setup

package_name = 'fumsnake_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', sorted(glob('launch/*.launch.py'))),
        # visualisation: rviz2 config and Foxglove layout (README, "Visualise")
        ('share/' + package_name + '/rviz', sorted(glob('rviz/*.rviz'))),
        ('share/' + package_name + '/foxglove', sorted(glob('foxglove/*.json'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='FUM-Snake 5 developers',
    maintainer_email='fumsnake@example.org',
    description='Launch files, rviz config and Foxglove layout for the FUM-Snake 5',
    license='Apache-2.0',
    entry_points={'console_scripts': []},
)
