from setuptools import find_packages, setup

package_name = 'fumsnake_nodekit'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='FUM-Snake 5 developers',
    maintainer_email='fumsnake@example.org',
    description='What every FUM-Snake 5 node is built from: parameter schemas, the main loop, '
                'diagnostics, pacing, command sources, child processes, the plant port',
    license='Apache-2.0',
)
